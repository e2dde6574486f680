"""The vehicle's MAVLink side: what ground stations send it (``gcs_messages``: every message
to its handler; ``commands``, ``param_protocol``, ``ftp_server``, refusals in ``link_guard``)
and what it sends them (``snapshot`` of the flight stack → ``telemetry`` messages →
``streams`` at their rates; ``standard_modes``, link health in ``link_health``). MAVLink's
integer scalings live here and in the HAL's HIL backend only."""
