"""The Safety panel of a robot link: the one safety state (no robot, disarmed, armed, fault,
e-stopped), the robot-link indicator with the ages of the last joint state and tactile message,
the counts of late and held ticks, skipped samples and superseded, malformed and clamped messages, and Arm,
Disarm, E-stop (the app binds E). The banner shows the same state through :func:`safety_banner_html`, and the
readouts say "no robot" rather than a rate through :func:`control_readout`."""

from __future__ import annotations

import math
from collections.abc import Callable

import viser

from reflexviz.backends.base import SafetyState, SafetyStatus
from reflexviz.runtime.session import Frame, FrameSource

STATE_COLOURS = {
    SafetyState.NO_ROBOT: "#495057", SafetyState.DISARMED: "#6c757d", SafetyState.ARMED: "#198754",
    SafetyState.FAULT: "#dc3545", SafetyState.ESTOPPED: "#dc3545",
}
BANNER_TEXT = {SafetyState.NO_ROBOT: "NO ROBOT", SafetyState.FAULT: "FAULT", SafetyState.ESTOPPED: "E-STOP"}


def _age(seconds: float) -> str:
    if math.isinf(seconds):
        return "never"
    return f"{1e3 * seconds:.0f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


def safety_banner_html(frame: Frame) -> str | None:
    """The banner while a robot link allows no motion (FAULT, E-STOP, NO ROBOT) — the state, why,
    and what to do — or None: the banner shows the controller's mode."""
    status = frame.safety
    if status is None or status.state not in BANNER_TEXT:
        return None
    why = status.refusal() or ""
    return (f"<div id='reflexviz-mode' data-mode='{frame.phase.value}' data-safety='{status.state.value}' "
            f"data-replay='false' style='background:{STATE_COLOURS[status.state]};color:white;"
            f"padding:6px 10px;border-radius:6px;font-weight:bold;font-size:1.3em;text-align:center'>"
            f"{BANNER_TEXT[status.state]}<div style='font-size:0.8em;font-weight:normal'>{why}</div></div>")


def control_readout(frame: Frame) -> str:
    """'running · control 200 Hz · real time × 1.00', or 'no robot' while nothing arrives."""
    status = frame.safety
    if status is not None and not status.link_ok:
        return f"**no robot** (joint state {_age(status.state_age_s)} old, tactile {_age(status.tactile_age_s)} old)"
    return (f"{'paused' if frame.paused else 'running'} · control {frame.control_rate_hz:.0f} Hz · "
            f"real time × {frame.realtime_factor:.2f}")


def state_html(status: SafetyStatus) -> str:
    reason = f"<div style='font-size:0.85em'>{status.reason}</div>" if status.reason else ""
    return (f"<div id='reflexviz-safety' data-state='{status.state.value}' style='background:"
            f"{STATE_COLOURS[status.state]};color:white;padding:4px 8px;border-radius:4px;font-weight:bold'>"
            f"{status.state.value.upper()}{reason}</div>")


def link_html(status: SafetyStatus) -> str:
    """The robot-link indicator: green while both streams are younger than the fault age."""
    colour, word = ("#198754", "up") if status.link_ok else ("#dc3545", "lost")
    return (f"<div id='reflexviz-link' data-link='{word}' style='margin-top:4px'>"
            f"<span style='display:inline-block;width:0.8em;height:0.8em;border-radius:50%;background:{colour}'>"
            f"</span> robot link {word} · joint state {_age(status.state_age_s)} · tactile {_age(status.tactile_age_s)}"
            f" <span style='color:#6c757d'>(fault above {_age(status.fault_age_s)})</span></div>")


def counts_text(status: SafetyStatus, scheduling: str) -> str:
    return (f"late ticks {status.late} · held ticks {status.holds} · skipped samples {status.skipped} · "
            f"superseded {status.superseded} · "
            f"malformed {status.malformed} · "
            f"clamped {status.clamped}  \ncontrol thread: {scheduling}")


class SafetyPanel:
    """Built in the GUI container open where it is made; ``update(frame)`` from the render thread."""

    def __init__(self, gui: viser.GuiApi, session: FrameSource, guard: Callable[[Callable[[], object]], None]):
        self.session = session
        with gui.add_folder("Safety"):
            self.state = gui.add_html(state_html(session.frame.safety))
            self.link = gui.add_html(link_html(session.frame.safety))
            self.counts = gui.add_markdown("")
            self.btn_arm = gui.add_button("Arm", color="green", icon=viser.Icon.PLAYER_PLAY,
                                          hint="Allow motion commands (clears a fault or an e-stop)")
            self.btn_disarm = gui.add_button("Disarm", icon=viser.Icon.PLAYER_PAUSE)
            self.btn_estop = gui.add_button("E-stop", color="red", icon=viser.Icon.HAND_STOP,
                                            hint="Zero velocity, held until a re-arm (E)")
            # A control process of its own (reflexviz hw): shown when it has ended, to start it again.
            self.btn_restart = gui.add_button("Restart control", color="orange", icon=viser.Icon.REFRESH,
                                              hint="Start the control process again", visible=False) \
                if hasattr(session, "restart") else None
        self.btn_arm.on_click(lambda _: guard(session.arm))
        self.btn_disarm.on_click(lambda _: session.disarm())
        self.btn_estop.on_click(lambda _: guard(session.estop))
        if self.btn_restart is not None:
            self.btn_restart.on_click(lambda _: guard(session.restart))

    def update(self, frame: Frame) -> None:
        status = frame.safety
        if status is None:
            return
        if self.btn_restart is not None and self.btn_restart.visible == self.session.alive:
            self.btn_restart.visible = not self.session.alive
        for handle, content in ((self.state, state_html(status)), (self.link, link_html(status)),
                                (self.counts, counts_text(status, self.session.scheduling))):
            if handle.content != content:
                handle.content = content
