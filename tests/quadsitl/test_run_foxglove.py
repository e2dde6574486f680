"""``quadsitl run --foxglove [PORT]`` hands each autopilot its live-view port."""
from __future__ import annotations

import pytest

from autopilot.cli import build_parser as autopilot_parser
from quadsitl_app.cli import build_parser
from quadsitl_app.launch import vehicle_commands


def _ports(argv: list[str]) -> list[str | None]:
    args = build_parser().parse_args(argv)
    out = []
    for k in range(args.count):
        ap = vehicle_commands(args, args.instance + k)[1]
        out.append(ap[ap.index("--foxglove-port") + 1] if "--foxglove-port" in ap else None)
    return out


def test_foxglove_defaults_to_foxglovess_port_and_counts_up_per_vehicle():
    assert _ports(["run"]) == [None]
    assert _ports(["run", "--foxglove"]) == ["8765"]
    assert _ports(["run", "--foxglove", "--count", "2"]) == ["8765", "8766"]
    assert _ports(["run", "--foxglove", "9000", "--count", "3"]) == ["9000", "9001", "9002"]
    assert _ports(["run", "--instance", "4", "--foxglove"]) == ["8765"]


@pytest.mark.parametrize("bad", ["0", "65536", "port"])
def test_a_bad_port_is_refused_by_both_command_lines(bad, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--foxglove", bad])
    if bad != "0":   # 0 is the autopilot's "off"
        with pytest.raises(SystemExit):
            autopilot_parser().parse_args(["--foxglove-port", bad])
    assert "port" in capsys.readouterr().err
