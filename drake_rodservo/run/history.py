"""The log of a servo run: one typed array per quantity, one row per camera frame."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class History:
    """Every logged quantity of a run, row k = camera frame k (K rows).

    Units: pixels for features and centerlines, controller units for dr, metres and
    radians for command and gripper pose, world metres for the true centerline.
    """

    time: np.ndarray  # (K,) s, when the controller saw frame k
    valid: np.ndarray  # (K,) bool, the frame gave features
    visible_fraction: np.ndarray  # (K,) of the rod's length in view (0 without a rod)
    babbling: np.ndarray  # (K,) bool, dr_k came from the initial babbling (Remark 2)
    recovering: np.ndarray  # (K,) bool, dr_k came from a recovery (core.servo)
    probing: np.ndarray  # (K,) bool, dr_k came from a probe (a stall's recovery)
    holding: np.ndarray  # (K,) bool, the run had converged and was holding the shape
    features: np.ndarray  # (K, p) s_k
    error: np.ndarray  # (K, p) e_k = s_k - s*
    pixel_error: np.ndarray  # (K,) RMS distance (px) of B s_k to B s*
    dr: np.ndarray  # (K, q) bounded motion commanded at frame k (controller units)
    command: np.ndarray  # (K, q) r_k (m, rad)
    command_clipped: np.ndarray  # (K,) bool, the scene's workspace guard clipped r_k
    jacobian: np.ndarray  # (K, p q) J_k after the update at frame k, rows of J
    gain: np.ndarray  # (K,) lambda_k
    updated: np.ndarray  # (K,) bool, the estimator updated J at frame k
    saturated: np.ndarray  # (K,) bool, the bound clipped dr_k
    hold: np.ndarray  # (K,) bool, no motion (no rod in view, or singular Phi)
    prediction_error: np.ndarray  # (K,) a priori T2 of eq. (24), ||ds - J_k-1 dr|| (px)
    posterior_error: np.ndarray  # (K,) a posteriori T2, ||ds - J_k dr|| (px)
    centerline: np.ndarray  # (K, 2 N) px
    rho: np.ndarray  # (K, N)
    true_centerline: np.ndarray  # (K, 2 M) world x, y (m), evaluation only
    gripper_pose: np.ndarray  # (K, 3) x, y (m), yaw (rad) of the held end, evaluation only
    T1: np.ndarray | None = None  # (K,) T1 of eq. (24), filled in by run.metrics
    true_jacobian: np.ndarray | None = None  # (K, p q) the oracle's J (NaN: none), sim only

    @classmethod
    def from_logs(
        cls, logs: dict[str, np.ndarray], time: np.ndarray, target: np.ndarray, motion_units
    ) -> History:
        """The history of a run from the closed loop's frame logs (servo.loop.LOGGED:
        name -> (size, K) array, column k recorded at time k T, before frame k's updates).

        A frame without a rod shows the last valid features (the error's reference) and
        repeats the last centerline seen (``valid`` says which); the command of frame k is
        r_k = r_k-1 + motion_units dr_k (the controller's state holds r_k-1 at k T)."""
        valid = logs["valid"][0] > 0.5
        status, diag, ctl = (logs[n] for n in ("supervisor_status", "estimator_diagnostics",
                                                "controller_status"))  # fmt: skip
        features = np.where(valid, logs["features"], logs["error"] + np.asarray(target)[:, None])
        centerline, rho = logs["centerline"].T.copy(), logs["rho"].T.copy()
        for k in range(1, len(valid)):
            if not valid[k]:
                centerline[k], rho[k] = centerline[k - 1], rho[k - 1]
        dr = logs["dr"].T
        return cls(
            time=np.asarray(time, dtype=float),
            valid=valid,
            visible_fraction=logs["visible_fraction"][0],
            babbling=status[0] > 0.5,
            recovering=status[1] > 0.5,
            probing=status[2] > 0.5,
            holding=status[3] > 0.5,
            features=features.T,
            error=logs["error"].T,
            pixel_error=logs["pixel_error"][0],
            dr=dr,
            command=logs["command"].T + np.asarray(motion_units) * dr,
            command_clipped=logs["command_clipped"][0] > 0.5,
            jacobian=logs["jacobian"].T,
            gain=logs["gain"][0],
            updated=diag[0] > 0.5,
            saturated=ctl[0] > 0.5,
            hold=ctl[1] > 0.5,
            prediction_error=diag[1],
            posterior_error=diag[2],
            centerline=centerline,
            rho=rho,
            true_centerline=logs["true_centerline"].T
            if "true_centerline" in logs
            else np.full((len(valid), 2), np.nan),  # a rig: no truth
            gripper_pose=logs["gripper_pose"].T,
            true_jacobian=logs["true_jacobian"].T if "true_jacobian" in logs else None,
        )

    def rows(self, start: int = 0, stop: int | None = None) -> History:
        """The frames start..stop of this history."""
        return History(**{k: (v[start:stop] if v is not None else None)
                          for k, v in dataclasses.asdict(self).items()})  # fmt: skip

    @classmethod
    def concatenate(cls, parts: list[History]) -> History:
        names = [f.name for f in dataclasses.fields(cls) if f.name != "T1"]
        values = {n: [getattr(h, n) for h in parts] for n in names}
        return cls(**{n: None if any(v is None for v in vs) else np.concatenate(vs)
                      for n, vs in values.items()})  # fmt: skip

    def __len__(self) -> int:
        return len(self.time)

    @property
    def servo(self) -> np.ndarray:
        """(K,) bool: frames after babbling."""
        return ~self.babbling

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def save(self, path: Path, **extra: np.ndarray) -> None:
        """Write every field (and `extra` arrays) to a compressed .npz file."""
        from drake_rodservo.io.outputs import atomic_path

        with atomic_path(Path(path).with_suffix(".npz")) as tmp:
            np.savez_compressed(tmp, **self.arrays(), **extra)

    @classmethod
    def load(cls, path: Path) -> History:
        with np.load(path) as data:
            names = [f.name for f in dataclasses.fields(cls)]
            fields = {n: data[n] for n in names if n in data}
        fields.setdefault("probing", np.zeros(len(fields["valid"]), dtype=bool))  # older logs
        fields.setdefault("visible_fraction", np.where(fields["valid"], 1.0, 0.0))  # older logs
        return cls(**fields)
