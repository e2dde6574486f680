"""Ground-station tools that work against any MAVLink vehicle (this SITL or real hardware).

Tools (each ``python -m gcs_scripts.<tool> --help``): ``upload_mission``, ``params``,
``make_paper_missions`` (old name ``make_seed_missions``). Libraries: ``link`` (connect, command
protocol), ``mission_file`` (.plan / QGC WPL 110), ``mission_client`` (mission protocol),
``param_client`` and ``param_file`` (parameter protocol, .params files).
"""
