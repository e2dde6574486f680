"""The node's side of flight logging: the recorder fed from the links and the control tick,
and MAVLink log download (LOG_REQUEST_* → LOG_ENTRY / LOG_DATA) served from --log-dir.

Without a log directory nothing is recorded and the log list is empty (LOG_ENTRY with
num_logs 0), as a PX4 without an SD card answers.

The live view (``start_live_view``: Foxglove's WebSocket protocol on 127.0.0.1:PORT) is fed by
the same recorder, with or without a log directory: the control loop's calls stay the same
appends to its queue.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.flightlog import NullRecorder, Recorder, mavlink_replies
from autopilot.flightlog.recorder import LOG_QUEUE_ITEMS
from autopilot.flightlog.log_protocol import LogProtocol, Pacer
from autopilot.flightlog.log_store import LogStore

if TYPE_CHECKING:
    from autopilot.node import AutopilotNode

REPLIES_PER_DATAGRAM = 40   # LOG_DATA frames batched into one UDP datagram (~4.5 kB)


class FlightRecording:
    def __init__(self, node: "AutopilotNode", log_dir: str | None, split: str = "flight",
                 foxglove_port: int = 0, queue_max: int = LOG_QUEUE_ITEMS):
        self.node = node
        self.split = split
        self.queue_max = queue_max
        self.recorder = (Recorder(log_dir, node.sysid, split=split, metadata=self._metadata(),
                                  queue_max=queue_max)
                         if log_dir else NullRecorder())
        self.enabled = bool(log_dir)
        self.live = None
        self.protocol = LogProtocol(LogStore(log_dir or "", active_path=self._active_path))
        self._pacer = Pacer(rate_per_s=4000, burst=200)
        self._link = None
        if log_dir:
            self._tap_links()
        if foxglove_port:
            self.start_live_view(foxglove_port)

    def _metadata(self) -> dict[str, str]:
        return {"airframe": self.node.cfg.airframe, "instance": str(self.node.cfg.instance)}

    def _active_path(self) -> str | None:
        rec = self.recorder
        return rec.active_path if rec.recording else None

    def _tap_links(self) -> None:
        for name, link in (("sim", self.node.sim), ("gcs", self.node.gcs), ("api", self.node.api)):
            if link is not None:   # a hardware backend without a MAVLink link has no "sim"
                link.tap = self._tap(name)

    def _tap(self, name: str):
        rec, node = self.recorder, self.node   # start_live_view taps again if it replaces rec
        return lambda direction, data: rec.datagram(name, direction, node.time_us, data)

    def start_live_view(self, port: int) -> int:
        """Serve the recorder's topics live on ws://127.0.0.1:``port``; the port bound is
        returned. Call before the node runs. Raises RuntimeError (port taken) or ValueError."""
        from autopilot.flightlog.live_view import LiveView   # loads the SDK only when asked

        if self.live is not None:
            raise RuntimeError("the live view is already running")
        live = LiveView(port, name=f"quadsitl sys{self.node.sysid}")
        self.live = live
        if self.enabled:
            self.recorder.attach_live(live)
        else:
            # Live only: a recorder without files, fed from the same taps and ticks.
            self.recorder = Recorder(None, self.node.sysid, split=self.split,
                                     metadata=self._metadata(), live=live,
                                     queue_max=self.queue_max)
            self.enabled = True
            self._tap_links()
            items = self.node.stack.mission_items
            if items:   # a stored mission, given to the NullRecorder at start-up
                self.recorder.mission_plan(self.node.time_us, items, None)
        return live.port

    # ---- the control loop's calls --------------------------------------------------------
    def tick(self) -> None:
        if not self.enabled:
            return
        n, s = self.node, self.node.stack
        armed = s.commander.armed
        r = s.controllers.report
        solve = r.solve_time_s if r is not None and r.solve_time_s == r.solve_time_s else None
        self.recorder.tick(s.time_us, s.ekf.output(), s.setpoint, s.cascade_status,
                           s.motor_cmd if armed else (0.0,) * 4, s.commander.mode, armed,
                           s.landed, controller=r.flying if r is not None else "pid",
                           branch=r.branches if r is not None else "", solve_s=solve,
                           cycle_s=n.cycle_perf.samples[-1] if n.cycle_perf.samples else None)

    def report_errors(self) -> None:
        err = self.recorder.take_error()
        if err:
            self.node.statustext(err, mavlink2.MAV_SEVERITY_ERROR)

    # ---- log download ---------------------------------------------------------------------
    def handle(self, link, m) -> bool:
        """A LOG_* request for us: taken (True), replies go out from ``poll``."""
        if not mavlink_replies.handles(m.get_type()):
            return False
        if mavlink_replies.dispatch(self.protocol, m, self.node.sysid):
            self._link = link
        return True

    @property
    def busy(self) -> bool:
        return self.protocol.busy and self._link is not None

    def poll(self) -> None:
        """Stream pending replies, paced on wall time (a link timer: the GCS's socket buffer
        fills in wall time, whatever the simulation's speed)."""
        if not self.busy:
            return
        replies = self.protocol.poll(self._pacer.allowance(time.monotonic()))
        self._pacer.spend(len(replies))
        link = self._link
        for i, r in enumerate(replies):
            link.queue(mavlink_replies.to_mavlink(r))
            if i % REPLIES_PER_DATAGRAM == REPLIES_PER_DATAGRAM - 1:
                link.flush()
        link.flush()

    def close(self) -> None:
        self.recorder.close()
