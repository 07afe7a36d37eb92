"""A connection to the app's port that closes before sending a byte is not a failed handshake.

Chromium opens a socket to a page's origin ahead of the next request and closes it unused when
it idles; a port probe does the same. websockets logs each as an error with a traceback
("opening handshake failed … did not receive a valid HTTP request", the stream ending after
0 bytes). The filter drops exactly those; a request that is sent and malformed is still logged.
"""

from __future__ import annotations

import logging

from websockets.exceptions import InvalidMessage

LOGGER = "websockets.server"  # the logger of websockets' server connections


class EmptyConnections(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if not isinstance(exc, InvalidMessage):
            return True
        while exc.__cause__ is not None:  # InvalidMessage ← EOFError (the request line) ← EOFError (the stream)
            exc = exc.__cause__
        return not (isinstance(exc, EOFError) and "stream ends after 0 bytes" in str(exc))


def ignore_empty_connections() -> None:
    """Install the filter on websockets' server logger (once)."""
    logger = logging.getLogger(LOGGER)
    if not any(isinstance(f, EmptyConnections) for f in logger.filters):
        logger.addFilter(EmptyConnections())
