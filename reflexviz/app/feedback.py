"""Every action answers where the user is looking: a toast in the viewport of the browser that
acted (every browser when none did, e.g. a scenario script), and the status line under the
mode banner. Long actions show a toast with a spinner that turns into their result."""

from __future__ import annotations

import viser

OK_SECONDS = 4.0
REFUSED_SECONDS = 8.0


class Progress:
    """A running action's toast: :meth:`done` or :meth:`failed` ends it."""

    def __init__(self, feedback: "Feedback", title: str, toasts: list):
        self._feedback, self._title, self._toasts = feedback, title, toasts

    def update(self, text: str) -> None:
        self._feedback.status.content = f"{self._title}: {text}"
        for t in self._toasts:
            t.body = text

    def done(self, text: str) -> None:
        self._end(text, "green", OK_SECONDS)
        self._feedback.status.content = f"{self._title}: {text}"

    def failed(self, text: str) -> None:
        self._end(text, "red", REFUSED_SECONDS)
        self._feedback.status.content = f"**{self._title} failed:** {text}"

    def _end(self, text: str, colour: str, seconds: float) -> None:
        for t in self._toasts:
            t.body, t.loading, t.color, t.auto_close_seconds = text, False, colour, seconds


class Feedback:
    """Toasts and the status line (a markdown handle)."""

    def __init__(self, server: viser.ViserServer, status: viser.GuiMarkdownHandle):
        self.server, self.status = server, status

    def _clients(self, client: viser.ClientHandle | None) -> list[viser.ClientHandle]:
        return [client] if client is not None else list(self.server.get_clients().values())

    def ok(self, text: str, client: viser.ClientHandle | None = None, title: str = "Done") -> None:
        self.status.content = text
        for c in self._clients(client):
            c.add_notification(title, text, color="green", auto_close_seconds=OK_SECONDS)

    def refused(self, text: str, client: viser.ClientHandle | None = None, title: str = "Refused") -> None:
        self.status.content = f"**{title}:** {text}"
        for c in self._clients(client):
            c.add_notification(title, text, color="red", auto_close_seconds=REFUSED_SECONDS)

    def progress(self, title: str, text: str, client: viser.ClientHandle | None = None) -> Progress:
        self.status.content = f"{title}: {text}"
        toasts = [c.add_notification(title, text, loading=True, with_close_button=False)
                  for c in self._clients(client)]
        return Progress(self, title, toasts)

    def clear(self) -> None:
        self.status.content = ""

    def guard(self, fn, client: viser.ClientHandle | None = None, done: str | None = None) -> bool:
        """Run ``fn``; a ValueError or OSError is refused with its message; ``done`` is said on success."""
        try:
            fn()
        except (ValueError, OSError) as e:
            self.refused(str(e), client)
            return False
        if done:
            self.ok(done, client)
        else:
            self.clear()
        return True
