"""The flight stack: the vehicle's logic without any I/O.

``FlightStack`` owns estimator → commander/navigator/failsafe → controller → mixer. It takes
sensor readings with their timestamps and returns motor commands; what it has to say (a
STATUSTEXT, a log event, a mission item reached) goes to a ``FlightEvents`` sink. No sockets,
no MAVLink, no clocks: wall time for link timers is one value the owner sets (``wall_s``).
The autopilot node (autopilot/node.py) wires it to the hardware and the ground stations.
"""
