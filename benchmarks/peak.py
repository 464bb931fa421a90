"""The peak resident memory of this process since it started: VmHWM of /proc/self/status (Linux). Not
``getrusage``'s ru_maxrss, which Linux carries across execve, so that a child started by a large parent
would report the parent's peak."""

from __future__ import annotations

import resource


def peak_bytes() -> int:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # elsewhere: KiB on Linux, bytes on macOS
