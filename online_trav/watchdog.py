"""``python -m online_trav.watchdog PID CMD...``: run CMD and end it, with everything it
started, once process PID is gone.

``--viz serve`` runs rerun's server as a child process in a process group of its own; a
stream killed by SIGKILL cannot stop it, and it lived on under PID 1 with the port taken.
The watchdog leads that group: it polls whether its parent is still the process that
started it and, once it is not, kills the whole group (itself included). On a normal close
the stream stops the group as before.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

POLL_S = 0.2


def main(argv: list[str]) -> int:
    parent, command = int(argv[0]), argv[1:]
    if os.getpgrp() != os.getpid():  # the group killed below must be its own
        raise SystemExit("online_trav.watchdog must lead its process group")
    child = subprocess.Popen(command)
    while child.poll() is None:
        if os.getppid() != parent:  # the stream is gone: re-parented to init or a reaper
            os.killpg(os.getpgrp(), signal.SIGKILL)
        time.sleep(POLL_S)
    return child.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
