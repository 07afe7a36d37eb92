"""Scheduling for the threads that keep a robot's period, as robot drivers do (ros2_control's
control thread runs SCHED_FIFO when it may): best effort, and it says what it got.

On a busy machine (a browser rendering in software, other processes) a thread at normal
priority waits for a core for tens of milliseconds; under the GIL it then waits again for the
thread holding it, which the interpreter asks to let go only every switch interval (5 ms by
default).
"""

from __future__ import annotations

import os
import sys

SWITCH_INTERVAL_S = 0.0005
"""How often a thread holding the GIL is asked to let go while a real-time thread waits for it."""


def prioritise(priority: int) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` (Linux: needs root or CAP_SYS_NICE), else
    nice −10 if allowed; shorten the interpreter's switch interval. Returns what it got."""
    if priority <= 0:
        return "normal scheduling"
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # pid 0: this thread
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)  # on Linux this thread only
        return "nice −10 (no real-time priority: needs root or CAP_SYS_NICE)"
    except (AttributeError, OSError):
        return "normal scheduling (no permission to raise it: periods may run late on a busy machine)"
