"""Looking at a flight: the rerun view that ``flightstack run/sim/replay --rerun FILE.rrd`` writes (the ``viz``
extra, rerun-sdk). Nothing onboard imports this package unless the operator asks for a view."""
