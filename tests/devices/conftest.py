import pytest

from tests.devices.firmware import build_firmware

# grbl-sim runs grbl's stepper interrupt on a second thread with no lock around the flags the
# main loop also writes (grbl's cli() only clears a bit the other thread reads when it starts a
# tick). Under load a cycle-stop flag is now and then lost and the simulated board stays in Run
# with its stepper off for good: a CI run saw 2 of about 40 moves stop so. A real board's
# interrupt is atomic, so this is the simulator's fault, never the driver's; a test that ends
# on it runs once more on a fresh board. A driver that really stops moving fails both times.
SIMULATOR_STALL = r"made no progress for [\d.]+ s \(track\.stall_s; state Run"


@pytest.fixture(scope="session")
def firmware_exe(tmp_path_factory):
    """grbl-sim built once for the session (skips when the tool is not on this machine)."""
    return build_firmware(tmp_path_factory.mktemp("grbl-build"))


def pytest_collection_modifyitems(items):
    for item in items:
        if "firmware_exe" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.flaky(reruns=1, only_rerun=[SIMULATOR_STALL]))
