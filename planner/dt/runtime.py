"""The onboard DT runtime's settings (``planners.yaml`` section ``dt``): the retries and the aids
that stand between the learned model and the safety gate. None of them reads the RTG: only the model does. Plain
data; no onnxruntime here.

The gate itself (``safety/gate.py``) is not configured here: the runtime is handed the gate's check and asks it
of every plan it considers, so that what it returns is what the gate lets fly.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DTRuntimeConfig:
    threads: int = field(default=1, metadata={"min": 1})
    """onnxruntime intra-op threads."""
    restart_withheld: bool = True
    """When the plan is withheld, the context restarts from the newest step and the DT is asked again at once.
    Stopped in front of an obstacle, the context fills with one repeated state, a history no expert flight holds,
    and the DT's answer repeats with it; a vehicle at rest with a one-step context is how every training flight
    began (docs/decisions.md D25)."""
    symmetric_retries: bool = True
    """When the DT's plan is withheld, ask the same DT again with the whole context seen under each of the other
    7 plane symmetries (rotations and reflections the model was trained under, D18) and turn each answer back; of
    those that pass, fly the one ending nearest the local target. The learned model is not exactly symmetric, so
    the copies differ, and where "straight on" is withheld one of them may go round (D23)."""
    guide_clearance_m: float = field(default=0.35, metadata={"min": 0.0, "max": 1.0})
    """When the straight way to the local target comes closer than this to a known obstacle, the DT is shown a
    target at the same distance turned toward the farthest point in sight along the least-cost way round on the
    local map (``planner.dt.guide``, D35), and its plans are judged against that target. 0 = off: the target on
    the straight segment toward the goal, as in the training data."""
    check_struck: bool = True
    """The guide counts occupied every cell that has held a camera return since it entered the map
    (``Observation.o_struck``), as the gate does; the DT still sees the map it was trained on (D36)."""

