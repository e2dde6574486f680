"""What every ``python -m gcs_scripts.<tool>`` shares: the --connect option and turning errors
into one clear line on stderr and a non-zero exit status, never a traceback."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from gcs_scripts.link import LinkError, use_signing_key
from quadsitl.signing import SigningKeyError, key_from_text

EXIT_FAILED = 1      # the vehicle refused or did not answer
EXIT_BAD_INPUT = 2   # bad command line or file (argparse uses 2 as well)


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", required=True, metavar="URL",
                        help="vehicle link: udpout:HOST:PORT (send first, e.g. "
                             "udpout:127.0.0.1:18570 for quadsitl/PX4 SITL instance 0), "
                             "udpin:HOST:PORT (bind and wait), udp://[HOST]:PORT, tcp:HOST:PORT")
    add_signing_argument(parser)
    parser.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                        help="how long to wait for the vehicle's HEARTBEAT (default 10 s)")


def add_signing_argument(parser: argparse.ArgumentParser) -> None:
    """``--signing-key``, for tools whose ``--connect`` is their own (optional) option."""
    use_signing_key(None)   # a tool's main() run twice in one process starts unsigned again
    parser.add_argument("--signing-key", action=_SigningKey, default=None, metavar="KEY",
                        help="sign what we send (MAVLink 2 signing): 64 hex digits, or a "
                             "passphrase whose SHA-256 is the key (MAVProxy's convention)")


class _SigningKey(argparse.Action):
    """Parsing the option is enough: every connection the tool opens then signs."""

    def __call__(self, parser, namespace, values, option_string=None):
        try:
            key = key_from_text(values)
        except SigningKeyError as exc:
            parser.error(str(exc))
        use_signing_key(key)
        setattr(namespace, self.dest, key)


def run(prog: str, body: Callable[[], int], input_errors: tuple[type[Exception], ...] = (),
        failures: tuple[type[Exception], ...] = ()) -> int:
    """``body()``'s exit status; ``input_errors`` exit 2, link problems and ``failures`` 1."""
    try:
        return body()
    except input_errors as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (LinkError, *failures) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
