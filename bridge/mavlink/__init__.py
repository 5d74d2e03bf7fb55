"""The vehicle's MAVLink side: links, telemetry, and the parameter, command and mission services."""
