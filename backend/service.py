"""The calibration service: its parts wired together for the app, OPC UA and the PLC planner.

Each part is one concept (no HTTP; refusals are raised and mapped to HTTP in
:mod:`backend.errors`):

- ``views`` (:mod:`backend.session_view`): a session record → the JSON everyone reads;
- ``records`` (:mod:`backend.records`): lock, load, revision-check, save + publish;
- ``analyzer`` (:mod:`backend.analyzer`): the one cached, time-limited station analyzer;
- ``sessions`` (:mod:`backend.session_data`): sessions, touches, stations, staleness, fixes;
- ``calibration`` (:mod:`backend.calibration`): solve, verify, accept, the stored outcome;
- ``registry`` (:mod:`backend.registry`): accepted calibrations, activation, ``/transform``;
- ``bundles`` (:mod:`backend.bundles`): bundle download and upload.

Routers take the part they need (:mod:`backend.deps`), never the store.
"""

from __future__ import annotations

from . import fixes
from .analyzer import Analyzer
from .bundles import Bundles
from .calibration import Calibration
from .config import Settings
from .events import EventBroker
from .failed_captures import FailedCaptures
from .plc_plan import PlcPlanner
from .records import SessionRecords
from .registry import Registry
from .session_data import SessionData
from .session_view import SessionView
from .sim_rig import SimulatedRig
from .sources import CameraSource, RobotTcp
from .store import Store


class Service:
    """The parts of the service over one store, broker, camera, robot gateway and sim rig."""

    def __init__(self, settings: Settings, store: Store, events: EventBroker,
                 camera: CameraSource, robot: RobotTcp, sim: SimulatedRig | None) -> None:
        self.settings = settings
        self.store = store
        self.events = events
        self.camera = camera
        self.robot = robot
        self.sim = sim
        self.failed_captures = FailedCaptures()
        consistency = fixes.ConsistencyCache()  # gross-mistake analysis per session data
        self.views = SessionView(consistency)
        self.records = SessionRecords(store, events, self.views)
        self.analyzer = Analyzer(settings, self.records)
        # another server on the same database accepted/activated: drop the cached answers
        self.registry = Registry(store, events)
        self.sessions = SessionData(settings, self.records, self.views, self.analyzer, camera,
                                    robot, sim, self.failed_captures)
        self.calibration = Calibration(settings, self.records, self.analyzer, consistency,
                                       self.registry)
        self.bundles = Bundles(settings, self.records, self.sessions, self.calibration)
        self.plc = PlcPlanner(self, tolerance_mm=settings.plc_tolerance_mm,
                              settle_s=settings.plc_settle_s)
