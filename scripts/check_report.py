"""What the consumer checks (`scripts/*_check.py`, run by `make check-lagrangebench` and
`make check-gns`) share: how they end."""

import sys

import numpy as np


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
