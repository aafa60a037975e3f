"""``scripts/discovery_server.py``: the Fast DDS discovery server of the venv, for networks without multicast.

    python scripts/discovery_server.py --address 10.0.0.1 --port 11811     # on one host of the run
    python scripts/run_stack.py --discovery server --discovery-server 10.0.0.1:11811 ...   # on every host

It runs the fastrtps wheel's own ``fastdds discovery -i 0 -l ADDRESS -p PORT`` (Fast DDS 2.14's
``fast-discovery-server``). The wheel installs that tool with a wrong RPATH ("libfastrtps.so.2.14: cannot
open shared object"), so this wrapper puts the venv's library folders on ``LD_LIBRARY_PATH`` first:
``<venv>/lib`` and ``<site-packages>/ros_fastrtps.libs`` (:func:`library_path`). SIGINT/SIGTERM stop it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import sysconfig
from collections.abc import Sequence
from pathlib import Path

from pher_msgs_py.exit_codes import ExitCode

DEFAULT_PORT = 11811


def library_path(prefix: Path | None = None, site_packages: Path | None = None) -> list[Path]:
    """The venv's folders holding libfastrtps and its dependencies (those that exist)."""
    prefix = Path(sys.prefix) if prefix is None else prefix
    site = Path(sysconfig.get_paths()["purelib"]) if site_packages is None else site_packages
    return [path for path in (prefix / "lib", site / "ros_fastrtps.libs") if path.is_dir()]


def server_command(address: str, port: int, server_id: int = 0) -> list[str]:
    """``fastdds discovery …`` through this interpreter (the wheel's ``bin/fastdds`` calls a bare ``python3``)."""
    tool = Path(sys.prefix) / "tools" / "fastdds" / "fastdds.py"
    if not tool.is_file():
        raise FileNotFoundError(f"{tool} is missing: install ros-jazzy-rclpy[fastrtps] into this venv")
    return [sys.executable, str(tool), "discovery", "-i", str(server_id), "-l", address, "-p", str(port)]


def server_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ if base is None else base)
    folders = [str(p) for p in library_path()]
    env["LD_LIBRARY_PATH"] = os.pathsep.join(folders + ([env["LD_LIBRARY_PATH"]] if env.get("LD_LIBRARY_PATH") else []))
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    return env


def _interrupt_group(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pid, signal.SIGINT)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="discovery_server.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--address", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"UDP port (default {DEFAULT_PORT})")
    args = parser.parse_args(argv)
    try:
        command = server_command(args.address, args.port)
    except FileNotFoundError as error:
        print(f"discovery_server: {error}", file=sys.stderr)
        return ExitCode.CONFIG_ERROR
    # Its own process group: the server (a grandchild, under fastdds.py) stops on SIGINT to the group.
    process = subprocess.Popen(command, env=server_environment(), start_new_session=True)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: _interrupt_group(process.pid))
    code = process.wait()
    return 0 if code in (0, -signal.SIGINT, 130) else code


if __name__ == "__main__":
    sys.exit(main())
