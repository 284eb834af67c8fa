"""The flight recorder: every topic of a flight into one MCAP file that Foxglove opens and a crash cannot spoil.

:mod:`recorder.topics` is the registry of topics and their JSON schemas, :mod:`recorder.writer` the recorder
(a bounded queue and one writer thread: logging never blocks the flight and a full disk never stops it),
:mod:`recorder.reader` reads a recording back, also one cut short by a crash, and :mod:`recorder.png16` is the
16-bit grayscale PNG codec of the depth frames.
"""
