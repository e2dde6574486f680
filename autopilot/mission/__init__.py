"""Mission, geofence and rally lists: storage (``store``), validation (``validate``) and the
vehicle side of the MAVLink mission protocol (``protocol``)."""
from autopilot.mission.protocol import MissionProtocol
from autopilot.mission.store import DEFAULT_CAPACITY, MissionStore, MissionStoreError, NoSpaceError
from autopilot.mission.validate import Verdict, validate_item, validate_list

__all__ = ["DEFAULT_CAPACITY", "MissionProtocol", "MissionStore", "MissionStoreError",
           "NoSpaceError", "Verdict", "validate_item", "validate_list"]
