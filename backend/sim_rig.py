"""The server-side simulated rig: a virtual gantry + camera + board from calib_core.simulate.

Holds the current commanded TCP, jogs it, captures at it, touches corners (true corner +
touch noise), and moves the board (at verification start, or on request). Its TCP and board
pose are saved in the store so a restarted server continues with the same rig.
"""

from __future__ import annotations

import threading

import numpy as np

from calib_core.messages import sentence
from calib_core.session import check_point3
from calib_core.simulate import (
    RigConfig,
    SimRig,
    calibration_station_offsets_mm,
    verification_station_tcps,
)

from .errors import Unprocessable
from .store import Store

#: the gantry's travel in this simulation, per axis, mm
WORKSPACE_MM = 2000.0
_KV = "sim_rig"


class SimulatedRig:
    def __init__(self, seed: int = 0, store: Store | None = None,
                 config: RigConfig | None = None) -> None:
        self._lock = threading.RLock()
        self.rig = SimRig(config or RigConfig(), int(seed))
        self.store = store
        self.tcp = np.array(self.rig.config.p0_tcp, dtype=float)
        self.board_moves = 0
        #: where the board starts (centred in view at the start TCP): reset() returns it here
        self.start_board2base = self.rig.board2base.copy()
        saved = store.get_kv(_KV) if store is not None else None
        if saved:
            self.tcp = np.array(saved["tcp"], dtype=float)
            self.rig.move_board(np.array(saved["board2base"], dtype=float))
            self.board_moves = int(saved.get("board_moves", 0))

    @property
    def board(self):
        return self.rig.board

    def _save(self) -> None:
        if self.store is not None:
            self.store.set_kv(_KV, {"tcp": self.tcp.tolist(),
                                    "board2base": self.rig.board2base.tolist(),
                                    "board_moves": self.board_moves})

    def jog(self, tcp) -> np.ndarray:
        """Move the gantry to a commanded TCP (base mm)."""
        p = check_point3(tcp, name="tcp")
        if np.any(np.abs(p) > WORKSPACE_MM):
            raise Unprocessable(
                code="out_of_reach", message_code="err_sim_out_of_reach",
                params={"tcp": str(p.tolist()), "travel": f"{WORKSPACE_MM:g}"},
                hint_items=[sentence("hint_sim_jog_within")], tcp=p.tolist(),
            )
        with self._lock:
            self.tcp = p
            self._save()
            return p.copy()

    def capture(self, tcp=None):
        """A Capture (image, cloud, tcp_reported, ...) at ``tcp`` (jogging there) or here."""
        with self._lock:
            if tcp is not None:
                self.jog(tcp)
            return self.rig.capture(self.tcp)

    def touch(self, corner: str) -> np.ndarray:
        with self._lock:
            return self.rig.touch(corner=corner)

    def move_board(self, board2base=None) -> np.ndarray:
        """Put the board at ``board2base`` (4×4), or at a random plausible new pose."""
        with self._lock:
            pose = self.rig.random_board_pose() if board2base is None else _pose4(board2base)
            self.rig.move_board(pose)
            self.board_moves += 1
            self._save()
            return self.rig.board2base.copy()

    def reset(self) -> None:
        """The board back at its start pose and the gantry at the start TCP (a new session on
        the simulator starts from the same rig, also after a restart)."""
        with self._lock:
            self.rig.move_board(self.start_board2base)
            self.tcp = np.array(self.rig.config.p0_tcp, dtype=float)
            self.board_moves = 0
            self._save()

    def state(self) -> dict:
        with self._lock:
            return {
                "tcp": self.tcp.tolist(),
                "suggested_tcp": self.rig.tcp_centred().tolist(),
                "p0_tcp": self.rig.config.p0_tcp.tolist(),
                # the simulator's station targets (calib_core.simulate, the wizard's jog
                # buttons): calibration offsets from P0, verification TCPs around the board
                "station_offsets_mm": calibration_station_offsets_mm(),
                "verification_tcps": {k: v.tolist() for k, v in
                                      verification_station_tcps(self.rig.tcp_centred()).items()},
                "board_moves": self.board_moves,
                "board": self.rig.board.to_dict(),
                "image_size": [self.rig.config.width, self.rig.config.height],
            }

    def truth(self) -> dict:
        """Ground truth of the simulation (for scripts and tests; a real rig has none)."""
        with self._lock:
            return {
                "cam2tool": self.rig.cam2tool.tolist(),
                "axis_matrix": self.rig.axis_matrix.tolist(),
                "board2base": self.rig.board2base.tolist(),
                "corners_base": {k: self.rig.true_corner_base(k).tolist() for k in "ABCD"},
            }


def _pose4(value) -> np.ndarray:
    """A 4×4 of finite numbers, or the InvalidInputError saying so (ragged lists included)."""
    from calib_core.errors import InvalidInputError

    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (4, 4) or not np.isfinite(a).all():
        raise InvalidInputError(message_code="err_sim_board2base", field="board2base",
                                hint_code="hint_sim_board2base")
    return a
