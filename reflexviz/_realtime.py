"""Scheduling for the threads that keep a robot's period, as robot drivers do (ros2_control's
control thread runs SCHED_FIFO when it may): best effort, and it says what it got.

On a busy machine (a browser rendering in software, other processes) a thread at normal
priority waits for a core for tens of milliseconds. Under the GIL a real-time thread then
waits again for whichever thread holds it: the interpreter asks that thread to let go only
every switch interval (5 ms by default), and if the machine has preempted it, only once it
runs again — so the process's other threads are raised too (nice −10), and the objects built
before the period starts are frozen out of the garbage collector, whose full passes over
them stop every thread for 100–400 ms on a loaded 2-core machine.
"""

from __future__ import annotations

import gc
import os
import sys

SWITCH_INTERVAL_S = 0.0005
"""How often a thread holding the GIL is asked to let go while a real-time thread waits for it."""


NICE = -10


def above(priority: int, steps: int) -> int:
    """The SCHED_FIFO priority ``steps`` above ``priority`` (at most 99; 0, normal scheduling, stays 0).
    A thread that feeds another runs above it: under FIFO, a thread at the same priority waits
    until the running one sleeps, so a control thread running late would starve its own input."""
    return min(priority + steps, 99) if priority > 0 else 0


def _raise_other_threads() -> bool:
    """Nice −10 for every thread of the process (and so for the threads they start)."""
    try:
        for tid in os.listdir("/proc/self/task"):
            if os.getpriority(os.PRIO_PROCESS, int(tid)) > NICE:
                os.setpriority(os.PRIO_PROCESS, int(tid), NICE)
        return True
    except (AttributeError, OSError):  # not Linux, or no permission
        return False


def prioritise(priority: int) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` (Linux: needs root or CAP_SYS_NICE), else
    nice −10 if allowed; raise the process's other threads to nice −10, shorten the interpreter's
    switch interval and freeze the objects built so far out of the collector. Returns what it got."""
    if priority <= 0:
        return "normal scheduling"
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.freeze()
    others = "" if _raise_other_threads() else "; other threads at normal priority"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # pid 0: this thread
        return f"SCHED_FIFO {priority}{others}"
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, NICE)  # on Linux this thread only
        return f"nice {NICE} (no real-time priority: needs root or CAP_SYS_NICE){others}"
    except (AttributeError, OSError):
        return "normal scheduling (no permission to raise it: periods may run late on a busy machine)"
