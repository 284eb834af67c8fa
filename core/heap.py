"""Python's cyclic garbage collector and a real-time loop.

A collection holds the GIL while it scans: every thread of the process stops for it, the event loop's setpoint
stream included. A full (generation-2) collection scans every tracked object, so its pause grows with the heap, and
an onboard process holds a large one from start-up alone (numpy, onnxruntime, MAVSDK, the model and the configs).
"""

from __future__ import annotations

import gc
import logging

log = logging.getLogger(__name__)


def freeze_start_up() -> int:
    """Collect once, then move every object alive now into the collector's permanent generation, which later
    collections do not scan: only what is made after this is scanned in flight. Call it once start-up is done
    (the model loaded, the link up), before arming. The frozen objects are still freed by reference counting; only
    a cycle among them is never collected, which start-up state, alive for the whole run, does not need.

    Returns how many objects are frozen (the process's total, earlier freezes included)."""
    gc.collect()
    gc.freeze()
    n = gc.get_freeze_count()
    log.info("start-up heap: %d objects frozen out of the cyclic collector", n)
    return n
