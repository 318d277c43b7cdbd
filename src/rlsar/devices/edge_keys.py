"""CurveZMQ keys for the edge link (``rlsar keys``): made owner-only, loaded with one-line errors.

The edge holds ``server.key_secret`` and ``authorized/`` (the client public keys
it accepts); the server holds ``client.key_secret`` and ``server.key``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from rlsar.errors import ConfigError

KEY_FILES = ("server.key", "server.key_secret", "client.key", "client.key_secret")
SECRET_MODE = 0o600  # secret keys: owner read and write only
FOLDER_MODE = 0o700  # the key folder: owner only


def make_keys(directory: str | Path, *, force: bool = False) -> dict[str, Any]:
    """Create CurveZMQ key pairs for the edge (``server``) and one client, and authorise it.

    Layout: ``server.key``/``server.key_secret``, ``client.key``/``client.key_secret``,
    and ``authorized/client.key`` (the public keys the edge accepts). The folder
    is made owner-only and the secret keys readable by their owner alone;
    existing keys are replaced only with ``force``.

    An existing folder that others may open is made owner-only too, and the
    returned ``"tightened"`` entry says from which mode (the CLI prints it).

    Raises:
        ConfigError: keys exist already and ``force`` is not set, the target is a
            file, or the folder or its keys cannot be written.
    """
    import zmq.auth

    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"{directory}: is a file, not a folder; rlsar keys makes a folder of keys")
    existing = [name for name in KEY_FILES if (directory / name).exists()]
    if existing and not force:
        raise ConfigError(f"{directory}: holds keys already ({', '.join(existing)}); "
                          "rlsar keys --force replaces them")
    made: dict[str, Any] = {}
    try:
        if directory.is_dir():
            mode = directory.stat().st_mode & 0o777
            if mode & ~FOLDER_MODE:  # others may list or enter it: it is about to hold secrets
                os.chmod(directory, FOLDER_MODE)
                made["tightened"] = (f"{directory}: mode {mode:o} changed to {FOLDER_MODE:o} "
                                     f"(it holds secret keys)")
        else:
            directory.mkdir(parents=True, mode=FOLDER_MODE)
            os.chmod(directory, FOLDER_MODE)  # whatever the umask
        server_pub, server_sec = zmq.auth.create_certificates(directory, "server")
        client_pub, client_sec = zmq.auth.create_certificates(directory, "client")
        for secret in (server_sec, client_sec):
            os.chmod(secret, SECRET_MODE)
        authorized = directory / "authorized"
        authorized.mkdir(exist_ok=True)
        (authorized / "client.key").write_text(Path(client_pub).read_text())
    except OSError as exc:
        where = exc.filename or directory
        raise ConfigError(f"{where}: cannot write the keys there ({exc.strerror}); choose a folder "
                          f"you may write") from None
    return {**made, "server": Path(server_sec), "client": Path(client_sec),
            "authorized": authorized}


def load_key(path: Path) -> tuple[bytes, bytes | None]:
    """A CurveZMQ key file's (public, secret) keys; a missing or bad file is one ConfigError."""
    import zmq.auth

    if not path.is_file():
        raise ConfigError(f"{path}: CurveZMQ key not found; make keys with rlsar keys {path.parent}")
    if path.name.endswith("_secret"):
        require_private(path)
    try:
        return zmq.auth.load_certificate(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: CurveZMQ key unreadable ({exc})") from None


def require_private(path: Path) -> None:
    """Refuse a secret key that anyone but its owner may read (one ConfigError with the fix)."""
    if not path.is_file():
        return  # load_key says what is missing
    mode = path.stat().st_mode & 0o777
    if mode & 0o077:
        raise ConfigError(f"{path}: a secret key readable by others (mode {mode:o}): anyone who can "
                          f"read it can pose as this side of the link; chmod 600 {path}")
