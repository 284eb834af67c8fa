"""The simulated PX4 in a process of its own, as PX4 SITL runs beside the companion: its physics and links do not
share the application's interpreter (and its GIL), so what the application's timing shows is the application's.

:class:`SimPX4Process` starts :class:`sim.vehicle.SimPX4` in a child process and answers the questions the
simulator asks of it (its true state, how the setpoints arrived, its mode changes) through a pipe; ``stop()`` ends
the child and waits for it.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import threading
from typing import Any

from sim.dynamics import DynamicsConfig, VehicleState

STOP_TIMEOUT_S = 10.0


def _serve(conn: Any, cfg_kwargs: dict[str, Any], dyn_cfg: DynamicsConfig) -> None:
    from sim.vehicle import SimPX4

    px4 = SimPX4(dyn_cfg=dyn_cfg, **cfg_kwargs).start()
    conn.send(("ready", px4.local_ports))
    try:
        while True:
            what, args = conn.recv()
            if what == "stop":
                break
            try:
                value = getattr(px4, what)
                conn.send(("ok", value(*args) if callable(value) else value))
            except Exception as exc:  # the question failed, the vehicle goes on
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except EOFError:  # the parent went away: stop flying
        pass
    finally:
        px4.stop()
        conn.close()


class SimPX4Process:
    """``SimPX4Process(dyn_cfg, api_port=..., gcs_port=...).start()``; ``truth()``, ``setpoint_stats()``,
    ``transitions()``, ``flight_mode``, ``stop()`` as :class:`sim.vehicle.SimPX4` has them."""

    def __init__(self, dyn_cfg: DynamicsConfig, **cfg_kwargs: Any) -> None:
        self.dyn_cfg, self.cfg_kwargs = dyn_cfg, cfg_kwargs
        self._proc: Any = None
        self._conn: Any = None
        self._lock = threading.Lock()
        self.local_ports: dict[str, int] = {}

    def start(self) -> SimPX4Process:
        ctx = mp.get_context("spawn")  # a fresh interpreter: no threads or sockets of the parent inherited
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, self.cfg_kwargs, self.dyn_cfg), name="simpx4",
                                 daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(30.0):
            self.stop()
            raise RuntimeError("the simulated PX4 process did not start within 30 s")
        _, ports = self._conn.recv()
        self.local_ports = ports
        return self

    def _ask(self, what: str, *args: Any) -> Any:
        with self._lock:
            self._conn.send((what, args))
            if not self._conn.poll(5.0):
                raise RuntimeError(f"the simulated PX4 process did not answer {what!r} within 5 s")
            kind, value = self._conn.recv()
        if kind == "error":
            raise RuntimeError(f"simulated PX4: {what}: {value}")
        return value

    def hook(self, name: str, *args: Any) -> Any:
        """Call one of the vehicle's methods by name, e.g. its fault hooks: ``hook("stall_telemetry", 5.0)``."""
        return self._ask(name, *args)

    def truth(self) -> VehicleState:
        return self._ask("truth")

    def setpoint_stats(self, window_s: float | None = None, between: tuple[float, float] | None = None) -> dict:
        return self._ask("setpoint_stats", window_s, between)

    def transitions(self) -> list:
        return [dataclasses.asdict(t) if dataclasses.is_dataclass(t) else t for t in self._ask("transitions")]

    @property
    def flight_mode(self) -> str:
        return self._ask("flight_mode")

    def stop(self) -> None:
        """End the child (asked first, then terminated if it does not go) and wait for it; idempotent."""
        proc, conn, self._proc, self._conn = self._proc, self._conn, None, None
        if proc is None:
            return
        try:
            with self._lock:
                conn.send(("stop", ()))
        except (OSError, ValueError):
            pass
        proc.join(STOP_TIMEOUT_S)
        if proc.is_alive():
            proc.terminate()
            proc.join(STOP_TIMEOUT_S)
        conn.close()
