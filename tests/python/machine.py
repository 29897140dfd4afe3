"""The machine's lock, as the Rust tests take it (tests/support.rs, `machine_alone`): an flock(2)
on `NASH_MACHINE_LOCK`, else `nash-machine.lock` in the temporary directory. A test whose verdict
depends on how promptly its processes run on the wall clock (a band of a real-time run, a pace)
holds it alone, so that no other test run of ours (another `cargo test`, a benchmark) shares the
machine with it. It waits as long as another holder needs."""

import contextlib
import fcntl
import os
import tempfile


def lock_path():
    return os.environ.get("NASH_MACHINE_LOCK") or os.path.join(tempfile.gettempdir(), "nash-machine.lock")


@contextlib.contextmanager
def alone():
    """Holds the machine exclusively for the `with` block."""
    with open(lock_path(), "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
