import pytest

from tests.devices.firmware import build_firmware


@pytest.fixture(scope="session")
def firmware_exe(tmp_path_factory):
    """grbl-sim built once for the session (skips when the tool is not on this machine)."""
    return build_firmware(tmp_path_factory.mktemp("grbl-build"))
