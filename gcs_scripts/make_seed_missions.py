"""The old name of :mod:`gcs_scripts.make_paper_missions`, kept so that
``python -m gcs_scripts.make_seed_missions --out DIR`` still works. It writes the same files,
under the new names (``quadrotor_model_*``, ``nmpc_vs_pid_*``; see mission_files/README.md)."""
from __future__ import annotations

import sys

from gcs_scripts.make_paper_missions import (PX4_DEFAULT_HOME, main, mission_from_path,
                                             write_paper_missions)

__all__ = ["PX4_DEFAULT_HOME", "main", "mission_from_path", "write_paper_missions"]

if __name__ == "__main__":
    sys.exit(main(prog="python -m gcs_scripts.make_seed_missions"))
