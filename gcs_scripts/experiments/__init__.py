"""The source papers' experiments as real SITL flights, and the Markdown report of them.

``python -m gcs_scripts.experiments [--only NAME] [--out DIR] [--quick] [--jobs N]``; one
module per paper (composite_pid, quadrotor_model, nmpc_vs_pid; formerly seed000, seed001,
seed002, still accepted by ``--only``), each giving its flights (``flight_specs``) and
the analysis of their records (``analyse`` → a report Section with tables and figures).
"""
