"""Vehicle parameters from the command line (MAVLink parameter protocol, PX4 bytewise encoding):

    python -m gcs_scripts.params --connect udpout:127.0.0.1:18570 get MIS_TAKEOFF_ALT
    python -m gcs_scripts.params --connect URL set MIS_TAKEOFF_ALT 5
    python -m gcs_scripts.params --connect URL list
    python -m gcs_scripts.params --connect URL save vehicle.params
    python -m gcs_scripts.params --connect URL load vehicle.params

``save``/``load`` use QGroundControl's .params format. ``load`` checks the whole file and the
vehicle's parameter list first, then sets only the values that differ. Exit status 0 on success,
1 if the vehicle refused a value or did not answer, 2 for a bad file or command line.
"""
from __future__ import annotations

import argparse
import sys

from gcs_scripts import param_client
from gcs_scripts.link import Link, connect
from gcs_scripts.param_client import ParamError
from gcs_scripts.param_file import ParamFileError, read_params_file, write_params_file
from gcs_scripts.tool import EXIT_FAILED, add_link_arguments, run

PROG = "python -m gcs_scripts.params"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Read, set, list, save and load vehicle "
                                "parameters over MAVLink (PX4/QGroundControl conventions).")
    add_link_arguments(p)
    p.add_argument("--timeout", type=float, default=param_client.TIMEOUT_S, metavar="S",
                   help=f"resend after this long without an answer (default "
                        f"{param_client.TIMEOUT_S} s)")
    p.add_argument("--retries", type=int, default=param_client.RETRIES, metavar="N",
                   help=f"resends before giving up (default {param_client.RETRIES})")
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    get = sub.add_parser("get", help="print one parameter's value")
    get.add_argument("name", metavar="NAME")
    set_ = sub.add_parser("set", help="set a parameter; fails if the vehicle keeps another value")
    set_.add_argument("name", metavar="NAME")
    set_.add_argument("value", type=float, metavar="VALUE")
    sub.add_parser("list", help="print every parameter: NAME<TAB>VALUE")
    save = sub.add_parser("save", help="write every parameter to a QGroundControl .params file")
    save.add_argument("file", metavar="FILE")
    load = sub.add_parser("load", help="set the vehicle's parameters from a .params file")
    load.add_argument("file", metavar="FILE")
    return p


def _load(link: Link, path: str, timing: dict) -> int:
    entries = read_params_file(path)
    on_vehicle = {p.name: p for p in param_client.list_all(link, **timing)}
    problems = []
    for e in entries:
        have = on_vehicle.get(e.name)
        if e.component != link.target_component:
            problems.append(f"{path}: line {e.line}: component {e.component} is not the "
                            f"connected autopilot component {link.target_component}")
        elif have is None:
            problems.append(f"{path}: line {e.line}: the vehicle has no parameter {e.name}")
        elif have.param_type != e.param_type:
            problems.append(f"{path}: line {e.line}: {e.name} is type {have.param_type} on the "
                            f"vehicle, {e.param_type} in the file")
    if problems:
        raise ParamFileError("\n".join(problems))
    changed, failed = 0, []
    for e in entries:
        if param_client.same_value(on_vehicle[e.name].value, e.value, e.param_type):
            continue
        try:
            param_client.set_value(link, e.name, e.value, e.param_type, **timing)
            changed += 1
        except ParamError as exc:
            failed.append(f"{path}: line {e.line}: {exc}")
    print(f"loaded {path}: {changed} changed, {len(entries) - changed - len(failed)} already "
          f"equal, {len(failed)} failed")
    for f in failed:
        print(f"{PROG}: error: {f}", file=sys.stderr)
    return EXIT_FAILED if failed else 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    timing = {"timeout_s": args.timeout, "retries": args.retries}

    def body() -> int:
        if args.action == "load":
            read_params_file(args.file)    # a bad file fails before we touch the link
        with connect(args.connect, args.heartbeat_timeout) as link:
            if args.action == "get":
                p = param_client.read(link, args.name, **timing)
                print(f"{p.name}\t{p.text}")
            elif args.action == "set":
                p = param_client.set_value(link, args.name, args.value, **timing)
                print(f"{p.name}\t{p.text}")
            elif args.action == "list":
                for p in param_client.list_all(link, **timing):
                    print(f"{p.name}\t{p.text}")
            elif args.action == "save":
                values = param_client.list_all(link, **timing)
                write_params_file(args.file, link.target_system, values)
                print(f"saved {len(values)} parameters to {args.file}")
            else:
                return _load(link, args.file, timing)
        return 0

    return run(PROG, body, input_errors=(ParamFileError,), failures=(ParamError,))


if __name__ == "__main__":
    sys.exit(main())
