"""``jitterloop keygen DIR``: a fresh SecOC key and Zenoh credentials for a deployment."""

from __future__ import annotations

from pathlib import Path

from jitterloop.services.cli.common import CliError

__all__ = ["register"]


def _cmd_keygen(args) -> int:
    from jitterloop.services.deploy.access_control import write_credentials, write_key_file
    from jitterloop.services.deploy.service_config import SERVICES

    args.dir.mkdir(parents=True, exist_ok=True)
    key, users = args.dir / "jitterloop.key", args.dir / "users.txt"
    for f in (key, users):
        if f.exists():
            raise CliError(f"{f} exists: nothing was overwritten (remove it to make a new one)")
    write_key_file(key)
    write_credentials(users, SERVICES)
    print(f"SecOC key: {key}\nZenoh credentials (one login per service): {users}\n"
          f"Name them in the service config: [security] secoc = true, key_file = ..., credentials = ...")
    return 0


def register(subparsers) -> None:
    """Add ``jitterloop keygen``."""
    p = subparsers.add_parser(
        "keygen",
        help="write a fresh SecOC key and Zenoh credentials for a deployment",
        description="Write DIR/jitterloop.key (the SecOC MAC key) and DIR/users.txt (one Zenoh login per "
                    "service, random passwords), mode 0600; never overwrites.",
    )
    p.add_argument("dir", type=Path, help="folder for the two files")
    p.set_defaults(func=_cmd_keygen)
