"""The air-to-ground radio link and the two-stage OFDMA user association (paper Sec. II-B, Eq. 1).

Channel: free-space path loss plus the mean LoS excess ``eta`` (Al-Hourani et al., 2014)::

    PL_iu = 20 log10(4 pi f_c d_iu / c) + eta                      (dB)
    G_iu  = 10 ** (-PL_iu / 10)                                    (power gain)

The paper prints ``G = 10^(-PL/20)`` (an amplitude gain); a power spectral density is scaled
by the *power* gain, so we use ``10^(-PL/10)`` (docs/scenario-p2.md).

SINR of user u towards UAV i counts as interference every *other* UAV that covers u (the
user lies inside its coverage disk); UAVs that do not cover u are not heard (their aperture
points elsewhere)::

    SINR_iu = P_t G_iu / (n_0 + sum_{j in S_u' \\ {i}} P_t G_ju)
    n_iu    = ceil(r_u / (W_RB log2(1 + SINR_iu)))                  (resource blocks)

Association, exactly the paper's two-stage heuristic:

- stage I: every covered user requests the UAV of best SINR; each UAV admits its requesters
  in decreasing SINR while their RBs fit in its budget;
- stage II: every rejected user requests its next-best covering UAV, which admits it if the
  RBs still fit (requesters of one round are again taken in decreasing SINR); repeated until
  the user is admitted or has tried every UAV that covers it.

:func:`associate` is the one implementation.  It is vectorised in numpy over users and UAVs,
and over a batch of placements (``uavs`` of shape ``[B, M, 2]``) so an optimiser can score
many candidate placements in one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.scenario import Scenario

C_LIGHT = 299_792_458.0  # m/s


@dataclass(frozen=True)
class RadioModel:
    """The link constants of a scenario, in linear SI units."""

    height_m: float  # UAV height above the users (serving level - ground level)
    coverage_radius_m: float
    f_c_hz: float
    eta_db: float
    tx_psd_w_hz: float
    noise_psd_w_hz: float
    rb_bandwidth_hz: float
    rbs_per_uav: int
    min_rate_bps: float
    area_m: float

    @classmethod
    def from_scenario(cls, s: Scenario) -> RadioModel:
        r = s.radio
        return cls(
            height_m=float(s.levels.serve - s.levels.ground),
            coverage_radius_m=float(r.coverage_radius_m),
            f_c_hz=float(r.f_c_hz),
            eta_db=float(r.eta_db),
            tx_psd_w_hz=10.0 ** ((r.tx_psd_dbm_hz - 30.0) / 10.0),
            noise_psd_w_hz=10.0 ** ((r.noise_psd_dbm_hz - 30.0) / 10.0),
            rb_bandwidth_hz=float(r.rb_bandwidth_hz),
            rbs_per_uav=int(r.rbs_per_uav),
            min_rate_bps=float(r.min_rate_bps),
            area_m=float(r.area_m),
        )

    @property
    def half_area_m(self) -> float:
        """The target area is the square [-A/2, A/2]^2 metres east/north of the origin."""
        return 0.5 * self.area_m

    def path_loss_db(self, d_m: ArrayLike) -> NDArray[np.float64]:
        """Free-space path loss plus eta at 3-D distance ``d_m`` (m), dB."""
        d = np.asarray(d_m, dtype=float)
        return 20.0 * np.log10(4.0 * math.pi * self.f_c_hz * d / C_LIGHT) + self.eta_db

    def power_gain(self, d_m: ArrayLike) -> NDArray[np.float64]:
        """Linear power gain 10^(-PL/10) at 3-D distance ``d_m`` (m)."""
        return 10.0 ** (-self.path_loss_db(d_m) / 10.0)

    def rbs_needed(self, sinr: ArrayLike) -> NDArray[np.float64]:
        """RBs a user needs at linear ``sinr`` for its rate r_u (inf where it cannot fit one UAV)."""
        sinr = np.asarray(sinr, dtype=float)
        per_rb = self.rb_bandwidth_hz * np.log2(1.0 + np.maximum(sinr, 0.0))  # bit/s per RB
        with np.errstate(divide="ignore"):
            n = np.where(per_rb > 0.0, np.ceil(self.min_rate_bps / per_rb - 1e-9), np.inf)
        n = np.maximum(n, 1.0)
        return np.where(n > self.rbs_per_uav, np.inf, n)

    @property
    def best_snr(self) -> float:
        """SNR of a user right under a UAV with no interference (linear)."""
        return float(self.tx_psd_w_hz * self.power_gain(self.height_m) / self.noise_psd_w_hz)

    @property
    def min_rbs(self) -> int:
        """Fewest RBs any user can need (at :attr:`best_snr`)."""
        n = float(self.rbs_needed(self.best_snr))
        return int(n) if math.isfinite(n) else self.rbs_per_uav + 1


def check_radio(s: Scenario) -> RadioModel:
    """The scenario's radio model, or ScenarioError (one line) when no user could ever be served."""
    m = RadioModel.from_scenario(s)
    if m.min_rbs > m.rbs_per_uav:
        raise ScenarioError(
            f"radio: a user right under a UAV needs more than radio.rbs_per_uav = {m.rbs_per_uav} RBs "
            f"for radio.min_rate_bps = {m.min_rate_bps:g}; lower the rate or raise the power/RBs"
        )
    return m


@dataclass(frozen=True)
class Association:
    """Outcome of :func:`associate`; leading ``[B]`` axis only for a batch of placements."""

    served: NDArray[np.int64]  # [B] or scalar: users admitted
    uav: NDArray[np.int64]  # [B, U] / [U]: serving UAV index, -1 if unserved
    rbs: NDArray[np.float64]  # [B, U] / [U]: RBs given to the user (0 if unserved)
    sinr_db: NDArray[np.float64]  # [B, U] / [U]: SINR to the serving UAV (-inf if unserved)
    rbs_used: NDArray[np.float64]  # [B, M] / [M]: RBs in use at each UAV
    covered: NDArray[np.bool_]  # [B, U] / [U]: user inside at least one coverage disk


def sinr_matrix(
    users: NDArray[np.float64], uavs: NDArray[np.float64], model: RadioModel
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Linear SINR [B, U, M] (-1 where uncovered) and the coverage mask, ``uavs`` is [B, M, 2]."""
    dx = users[None, :, None, 0] - uavs[:, None, :, 0]
    dy = users[None, :, None, 1] - uavs[:, None, :, 1]
    d2 = dx * dx + dy * dy
    cov = d2 <= model.coverage_radius_m**2
    const = (
        model.tx_psd_w_hz * (C_LIGHT / (4.0 * math.pi * model.f_c_hz)) ** 2 * 10.0 ** (-model.eta_db / 10.0)
    )
    rx = np.where(cov, const / (d2 + model.height_m**2), 0.0)  # P_t G, W/Hz
    total = rx.sum(axis=2, keepdims=True)
    sinr = np.where(cov, rx / (model.noise_psd_w_hz + (total - rx)), -1.0)
    return sinr, cov


def associate(users: ArrayLike, uavs: ArrayLike, scenario: Scenario | RadioModel) -> Association:
    """Two-stage best-SINR OFDMA association of ``users`` [U, 2] to ``uavs`` [M, 2] or [B, M, 2].

    Positions are metres east/north of the origin, all UAVs at the serving level, users on the
    ground.  Returns who serves whom, with how many RBs; ``served`` is the paper's |S^u_t|.
    """
    model = scenario if isinstance(scenario, RadioModel) else RadioModel.from_scenario(scenario)
    X = np.asarray(users, dtype=float).reshape(-1, 2)
    P = np.asarray(uavs, dtype=float)
    single = P.ndim <= 2
    P = P.reshape(1, -1, 2) if single else P
    B, M = P.shape[0], P.shape[1]
    U = X.shape[0]
    uav = np.full(B * U, -1, dtype=np.int64)
    rbs = np.zeros(B * U)
    sinr_srv = np.full(B * U, -np.inf)
    left = np.full(B * M, float(model.rbs_per_uav))
    if M == 0 or U == 0:
        covered = np.zeros((B, U), dtype=bool)
    else:
        sinr, cov = sinr_matrix(X, P, model)
        covered = cov.any(axis=2)
        flat = np.flatnonzero(covered)  # b * U + u of every covered user, still unassigned
        rows = sinr.reshape(B * U, M)[flat]  # [K, M] SINR to each UAV, -1: not covering
        n_cov = cov.reshape(B * U, M)[flat].sum(axis=1)
        for rnd in range(M):
            keep = n_cov > rnd
            if not keep.all():
                flat, rows, n_cov = flat[keep], rows[keep], n_cov[keep]
            if flat.size == 0:
                break
            # the request of this round: the rnd-th best covering UAV of each unassigned user
            if rnd == 0:
                i = np.argmax(rows, axis=1)
            else:
                i = np.argsort(-rows, axis=1, kind="stable")[:, rnd]
            s = rows[np.arange(flat.size), i]
            n = model.rbs_needed(s)  # inf if more than one UAV's RBs
            key = (flat // U) * M + i
            fin = np.isfinite(n)
            demand = np.bincount(key[fin], weights=n[fin], minlength=B * M)
            over = demand > left + 1e-9  # UAVs that cannot take all their requesters
            ok = fin & ~over[key]
            part = np.flatnonzero(fin & over[key])
            if part.size:
                # those UAVs admit in decreasing SINR while the RBs fit (prefix: needs grow as SINR falls)
                srt = part[np.lexsort((-s[part], key[part]))]
                k_s, n_s = key[srt], n[srt]
                csum = np.cumsum(n_s)
                first = np.ones(k_s.size, dtype=bool)
                first[1:] = k_s[1:] != k_s[:-1]
                start = np.maximum.accumulate(np.where(first, np.arange(k_s.size), 0))
                within = csum - csum[start] + n_s[start]
                fits = within <= left[k_s] + 1e-9
                blocked = np.maximum.accumulate(np.where(~fits, np.arange(k_s.size), -1))
                ok[srt] = fits & (blocked < start)
            if ok.any():
                f = flat[ok]
                uav[f] = i[ok]
                rbs[f] = n[ok]
                sinr_srv[f] = s[ok]
                left -= np.bincount(key[ok], weights=n[ok], minlength=B * M)
            rej = ~ok
            flat, rows, n_cov = flat[rej], rows[rej], n_cov[rej]
    uav, rbs, sinr_srv = uav.reshape(B, U), rbs.reshape(B, U), sinr_srv.reshape(B, U)
    served = (uav >= 0).sum(axis=1).astype(np.int64)
    with np.errstate(divide="ignore"):
        sinr_db = 10.0 * np.log10(np.where(np.isfinite(sinr_srv), sinr_srv, 0.0))
    used = (float(model.rbs_per_uav) - left).reshape(B, M)
    if single:
        return Association(served[0], uav[0], rbs[0], sinr_db[0], used[0], covered[0])
    return Association(served, uav, rbs, sinr_db, used, covered)
