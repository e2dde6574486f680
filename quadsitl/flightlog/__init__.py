"""The flight-log format: topic names and schemas (topics), MAVLink frames as recorded
(frames), and reading a log back (reader). The autopilot writes logs (autopilot.flightlog:
recorder, MCAP writer, live view, download); the ground-station tools read them from here."""
