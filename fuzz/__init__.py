"""Fuzzing the inputs a vehicle takes from outside: MAVLink datagrams, the autopilot's message
handlers in flight, mission, parameter and airframe files (``fuzz.targets``). Driven by
hypothesis; ``python -m fuzz --seconds N`` for a long run, tests/reliability/test_fuzz.py for
the brief one CI makes. Needs the test extra (``pip install -e '.[test]'``)."""
