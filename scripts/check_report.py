"""What the consumer checks (`scripts/*_check.py`, run by `make check-lagrangebench` and
`make check-gns`) share: how they end."""

import os
import sys
import threading
import time

import numpy as np

# As `dataset::resources::Watchdog` in the harness: a check may take the resident memory it
# started with plus this share of what the machine had available.
CEILING_SHARE = 0.85
# The status a check stopped for memory exits with (the harness's, EX_TEMPFAIL).
OVER_MEMORY = 75
PAGE = os.sysconf("SC_PAGE_SIZE")
GIB = 2**30


def loss_summary(losses):
    """The logged training losses in the checks' JSON line: how many, first, last, and the
    mean of the last 5 (single steps are noisy)."""
    return {
        "steps_logged": len(losses),
        "first_loss": losses[0] if losses else None,
        "last_loss": losses[-1] if losses else None,
        "mean_loss_last_5": float(np.mean(losses[-5:])) if losses else None,
    }


def finish(consumer, problems):
    """Prints each problem on stderr as `<consumer> check: ...`; returns the exit status, 1 if
    there was any."""
    for problem in problems:
        print(f"{consumer} check: {problem}", file=sys.stderr)
    return 1 if problems else 0


def available_bytes():
    """MemAvailable from /proc/meminfo."""
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("/proc/meminfo has no MemAvailable")


def resident_bytes(pid="self"):
    """The resident set of a process (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * PAGE
    except (FileNotFoundError, ProcessLookupError):
        return 0


class Watchdog:
    """Stops the check, with what it was doing and the ceiling, when the resident memory of
    this process and its children passes the ceiling: a message instead of the kernel's
    out-of-memory kill, which would take the machine's other work with it."""

    def __init__(self, consumer, doing):
        self.consumer = consumer
        self.doing = doing
        self.children = []
        self.ceiling = resident_bytes() + CEILING_SHARE * available_bytes()
        threading.Thread(target=self._watch, daemon=True).start()

    def watch_child(self, pid):
        self.children.append(pid)

    def _watch(self):
        while True:
            used = resident_bytes() + sum(resident_bytes(pid) for pid in self.children)
            if used > self.ceiling:
                print(
                    f"{self.consumer} check: stopped while {self.doing}: resident memory "
                    f"{used / GIB:.1f} GiB passed the ceiling {self.ceiling / GIB:.1f} GiB "
                    f"(start + {CEILING_SHARE:.0%} of what was available)",
                    file=sys.stderr,
                    flush=True,
                )
                for pid in self.children:
                    try:
                        os.kill(pid, 9)
                    except ProcessLookupError:
                        pass
                os._exit(OVER_MEMORY)
            time.sleep(0.05)
