"""The vehicle link: MAVSDK telemetry, offboard setpoints, RC, QGC params and commands."""
