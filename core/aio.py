"""asyncio helpers every stage's ``close()`` shares."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterable


async def cancel_all(tasks: Iterable[asyncio.Task], swallow_errors: bool = False) -> None:
    """Cancel ``tasks`` and wait for each to end (its CancelledError is expected; with ``swallow_errors`` an
    exception it ended with is too: a closing application must close everything once)."""
    tasks = list(tasks)
    for t in tasks:
        t.cancel()
    quiet = (asyncio.CancelledError, Exception) if swallow_errors else (asyncio.CancelledError,)
    for t in tasks:
        with contextlib.suppress(*quiet):
            await t
