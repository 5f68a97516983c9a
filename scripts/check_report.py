"""What the consumer checks (`scripts/*_check.py`, run by `make check-lagrangebench` and
`make check-gns`) share: how they end."""

import sys


def finish(consumer, problems):
    """Prints each problem on stderr as `<consumer> check: ...`; returns the exit status, 1 if
    there was any."""
    for problem in problems:
        print(f"{consumer} check: {problem}", file=sys.stderr)
    return 1 if problems else 0
