"""The rigid IMU array seen from the virtual frame, and the paper's least-squares maps (eqs. 6–9).

For IMU i at position ``r_i`` (virtual frame) with rotation ``R_i = R_imu_virtual``, after
intrinsic correction, on a rigid body with rate ω, angular acceleration α and specific force
``a`` at the virtual origin (all in the virtual frame)::

    ω_i = R_i ω
    a_i = R_i (a + α×r_i + ω×(ω×r_i)) = R_i a + Y_i α + S_i(ω),   Y_i = −R_i [r_i]×

Stacking the N IMUs: ``ω_m = N ω``, ``a_m = N a + Y α + S(ω)`` with N, Y of shape (3N, 3).
The gyro estimate is ``ω = N⁺ ω_m``; α is eliminated by the left-nullspace projector Zᵀ of Y
(ZᵀY = 0), giving ``a = T (a_m − S(ω))`` with ``T = (ZᵀN)⁺ Zᵀ``. With per-IMU noise sigmas both
maps become weighted least squares (rows whitened before the same formulas).

Rank of Y: its singular values ``s`` are compared to ``rank_tol · s_max``; directions below are
treated as unobservable (for a column of IMUs: angular acceleration about the column axis), so
their tiny lever arms go to the residual instead of amplifying noise. The default tolerance,
``DEFAULT_RANK_TOL = 0.05``, keeps a direction only when its lever arm is at least 5% of the
array's largest one; it is explicit in every summary.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration
from vimu.fusion import DEFAULT_RANK_TOL

CENTROID = "centroid"


class UnobservableWarning(UserWarning):
    """A direction of angular acceleration cannot be observed by this array geometry."""


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) → (..., 3, 3) cross-product matrices, ``skew(a) @ b == a × b``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def quadratic_rates(omega: np.ndarray) -> np.ndarray:
    """(n, 3) rad/s → (n, 6) rad²/s²: (ωx², ωy², ωz², ωxωy, ωxωz, ωyωz)."""
    w = np.asarray(omega, dtype=float)
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    return np.stack([x * x, y * y, z * z, x * y, x * z, y * z], axis=1)


@dataclass(frozen=True)
class FusionMaps:
    """Linear maps of one array geometry (and weighting) from stacked measurements to the virtual IMU.

    gyro: (3, 3N) ``ω_v = gyro @ ω_m``; accel: (3, 3N) ``a_v = accel @ (a_m − S(ω_v))``;
    alpha: (3, 3N) ``α = alpha @ (a_m − S(ω_v))`` or ``None`` when Y is rank-deficient;
    singular_values: (3,) of the (weighted) Y, descending, 1/m·m = m; rank: observable α directions;
    unobservable_axes: (3 − rank, 3) unit axes (virtual frame) of unobservable α.
    gyro_hat, accel_hat: (3N, 3N) projections onto what the model explains (for residuals).
    accel_q, alpha_q: (3, 6) the maps applied to the centripetal matrix Q (see ``ImuArray.Q``).
    """

    gyro: np.ndarray
    accel: np.ndarray
    alpha: np.ndarray | None
    singular_values: np.ndarray
    rank: int
    unobservable_axes: np.ndarray
    gyro_hat: np.ndarray
    accel_hat: np.ndarray
    accel_q: np.ndarray  # (3, 6) accel @ Q: the centripetal correction of the fused specific force
    alpha_q: np.ndarray | None  # (3, 6) alpha @ Q


@dataclass(frozen=True)
class ImuArray:
    """IMUs of one rigid body expressed in the virtual frame.

    names: (N,) IMU names; R_imu_virtual: (N, 3, 3) rotation virtual → IMU i;
    p_virtual_imu: (N, 3) m, IMU positions in the virtual frame;
    R_body_virtual: (3, 3), p_body_virtual: (3,) m — the virtual frame in the body frame;
    reference: ``"centroid"`` or the name of the member IMU that defines the virtual frame.
    """

    names: tuple[str, ...]
    R_imu_virtual: np.ndarray
    p_virtual_imu: np.ndarray
    R_body_virtual: np.ndarray
    p_body_virtual: np.ndarray
    reference: str
    rank_tol: float = DEFAULT_RANK_TOL
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def N(self) -> np.ndarray:
        """(3N, 3) stacked ``R_imu_virtual``."""
        return self.R_imu_virtual.reshape(-1, 3)

    @property
    def Y(self) -> np.ndarray:
        """(3N, 3) m, stacked ``−R_i [r_i]×``: how α appears in the accelerometers."""
        return (-self.R_imu_virtual @ skew(self.p_virtual_imu)).reshape(-1, 3)

    @property
    def Q(self) -> np.ndarray:
        """(3N, 6) m: ``S(ω) = Q q(ω)`` with q = (ωx², ωy², ωz², ωxωy, ωxωz, ωyωz).

        ω×(ω×r) = (ωωᵀ − |ω|² I) r is linear in those six products, so the centripetal term
        of every IMU and every epoch is one matrix product.
        """
        x, y, z = self.p_virtual_imu.T
        zero = np.zeros_like(x)
        C = np.stack(
            [
                np.stack([zero, -x, -x, y, z, zero], axis=-1),
                np.stack([-y, zero, -y, x, zero, z], axis=-1),
                np.stack([-z, -z, zero, zero, x, y], axis=-1),
            ],
            axis=1,
        )  # (N, 3, 6)
        return (self.R_imu_virtual @ C).reshape(-1, 6)

    def centripetal(self, omega: np.ndarray) -> np.ndarray:
        """S(ω): (n, N, 3) m/s², each IMU's ``R_i ω×(ω×r_i)`` for rates ``omega`` (n, 3) rad/s."""
        return (quadratic_rates(omega) @ self.Q.T).reshape(len(omega), len(self), 3)

    def subset(self, members: Sequence[str] | np.ndarray) -> ImuArray:
        """The same virtual frame seen by a subset of the IMUs (names or a boolean mask)."""
        mask = np.asarray(members)
        if mask.dtype != bool:
            mask = np.isin(np.array(self.names), mask)
        names = tuple(n for n, keep in zip(self.names, mask, strict=True) if keep)
        return ImuArray(
            names,
            self.R_imu_virtual[mask],
            self.p_virtual_imu[mask],
            self.R_body_virtual,
            self.p_body_virtual,
            self.reference,
            self.rank_tol,
        )

    def maps(self, gyro_sigma: np.ndarray | None = None, accel_sigma: np.ndarray | None = None) -> FusionMaps:
        """The fusion maps, optionally weighted by per-IMU sigmas ((N,) or (N, 3), any common unit)."""
        key = (
            None if gyro_sigma is None else np.asarray(gyro_sigma).tobytes(),
            None if accel_sigma is None else np.asarray(accel_sigma).tobytes(),
        )
        if key not in self._cache:
            self._cache[key] = self._maps(gyro_sigma, accel_sigma)
        return self._cache[key]

    def _row_weights(self, sigma: np.ndarray | None) -> np.ndarray:
        if sigma is None:
            return np.ones(3 * len(self))
        s = np.broadcast_to(np.asarray(sigma, dtype=float).reshape(len(self), -1), (len(self), 3))
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise VimuError("noise sigmas must be positive and finite", source="fusion", field="sigma")
        return 1.0 / s.reshape(-1)

    def _maps(self, gyro_sigma, accel_sigma) -> FusionMaps:
        if len(self) < 2:
            raise VimuError(f"an array needs at least 2 IMUs, got {len(self)}", source="fusion", field="imus")
        N, Y = self.N, self.Y
        # Gyro: weighted least squares, N always has full column rank (stacked rotations).
        wg = self._row_weights(gyro_sigma)
        Ng = N * wg[:, None]
        gyro = np.linalg.pinv(Ng) * wg[None, :]
        gyro_hat = N @ gyro
        # Accel: eliminate α with the left-nullspace projector of the (whitened) Y.
        wa = self._row_weights(accel_sigma)
        Nw, Yw = N * wa[:, None], Y * wa[:, None]
        U, s, Vt = np.linalg.svd(Yw, full_matrices=True)
        rank = int(np.sum(s > self.rank_tol * s[0])) if s[0] > 0 else 0
        Z = U[:, rank:]
        M = Z.T @ Nw
        sm = np.linalg.svd(M, compute_uv=False)
        if sm[-1] <= 1e-9 * max(sm[0], 1.0):
            raise VimuError(
                "the specific force at the virtual origin is not observable from this geometry "
                "(is the reference origin off the line of a collinear array?)",
                source="fusion",
                field="reference",
            )
        accel = np.linalg.pinv(M) @ Z.T * wa[None, :]
        A = np.hstack([Nw, Yw @ Vt[:rank].T])  # the model with only the observable α directions
        accel_hat = (A @ np.linalg.pinv(A)) * wa[None, :] / wa[:, None]  # W^-½ P W^½
        alpha = None
        if rank == 3:
            alpha = np.linalg.pinv(np.hstack([Nw, Yw]))[3:] * wa[None, :]
        Q = self.Q
        return FusionMaps(
            gyro,
            accel,
            alpha,
            s,
            rank,
            Vt[rank:],
            gyro_hat,
            accel_hat,
            accel @ Q,
            None if alpha is None else alpha @ Q,
        )

    def check_observability(self, maps: FusionMaps | None = None) -> FusionMaps:
        """The maps, warning (``UnobservableWarning``) for each unobservable α direction."""
        maps = maps or self.maps()
        for axis in maps.unobservable_axes:
            ratio = maps.singular_values[-1] / maps.singular_values[0]
            warnings.warn(
                f"angular acceleration about axis [{axis[0]:+.3f}, {axis[1]:+.3f}, {axis[2]:+.3f}] "
                f"(virtual frame) is not observable: Y's singular values are "
                f"{np.array2string(maps.singular_values, precision=4)} m (smallest/largest {ratio:.3g} "
                f"< rank tolerance {self.rank_tol:g}); the gyro and specific force are unaffected",
                UnobservableWarning,
                stacklevel=3,
            )
        return maps

    def gains(self) -> dict[str, np.ndarray]:
        """Per-axis virtual-IMU sigma for unit, independent per-IMU sigma: ``gyro``, ``accel`` (3,)."""
        m = self.maps()
        return {"gyro": np.sqrt(np.sum(m.gyro**2, axis=1)), "accel": np.sqrt(np.sum(m.accel**2, axis=1))}

    def covariance(
        self, per_imu_sigma: np.ndarray, sensor: str, maps: FusionMaps | None = None
    ) -> np.ndarray:
        """(3, 3) virtual-IMU covariance for independent per-IMU noise.

        per_imu_sigma: (N,) or (N, 3) per-axis sigmas (same unit in, squared unit out; pass
        densities to get density² — the linear map is the same). sensor: ``"gyro"`` or ``"accel"``.
        """
        m = maps or self.maps()
        G = {"gyro": m.gyro, "accel": m.accel}[sensor]
        s = np.broadcast_to(np.asarray(per_imu_sigma, dtype=float).reshape(len(self), -1), (len(self), 3))
        return (G * s.reshape(-1) ** 2) @ G.T


def build_array(
    calibs: Sequence[ImuCalibration], reference: str = CENTROID, *, rank_tol: float = DEFAULT_RANK_TOL
) -> ImuArray:
    """The array of ``calibs`` in the virtual frame chosen by ``reference``.

    ``reference`` is a member IMU's name (its frame is the virtual frame), or ``"centroid"``:
    the first IMU's orientation with the origin at the positions' centroid, which minimizes the
    accelerometer noise gain of a nearly collinear array (no lever arm to extrapolate over).
    """
    calibs = list(calibs)
    names = [c.name for c in calibs]
    if len(calibs) < 2:
        raise VimuError(f"fusion needs at least 2 IMUs, got {len(calibs)} ({', '.join(names)})", field="imus")
    if len(set(names)) != len(names):
        raise VimuError(f"IMU names repeat: {', '.join(names)}", field="imus")
    if not 0 < rank_tol < 1:
        raise VimuError(f"rank tolerance must be in (0, 1), got {rank_tol}", field="rank_tol")
    R_imu_body = np.stack([c.R_imu_body for c in calibs])
    p_body_imu = np.stack([c.p_body_imu for c in calibs])
    if reference == CENTROID:
        R_body_virtual = calibs[0].R_body_imu
        p_body_virtual = p_body_imu.mean(axis=0)
    elif reference in names:
        ref = calibs[names.index(reference)]
        R_body_virtual, p_body_virtual = ref.R_body_imu, ref.p_body_imu
    else:
        raise VimuError(
            f"unknown reference '{reference}': use 'centroid' or one of {', '.join(names)}", field="reference"
        )
    R_imu_virtual = R_imu_body @ R_body_virtual
    p_virtual_imu = (p_body_imu - p_body_virtual) @ R_body_virtual  # rows: R_virtual_body (p − p0)
    return ImuArray(
        tuple(names), R_imu_virtual, p_virtual_imu, R_body_virtual, p_body_virtual, reference, rank_tol
    )
