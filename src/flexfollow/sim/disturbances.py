"""Environmental disturbances and sensor noise, each driven by its own seed.

* :class:`OceanCurrent` — a mean current plus a slow first-order
  Gauss-Markov walk (enters marine models through relative velocity).
* :class:`Wind` — a mean wind plus Gauss-Markov gusts (multirotor drag).
* :class:`GnssNoise` — GNSS position error, white or time-correlated.

First-order Gauss-Markov process (Brown & Hwang 2012, *Introduction to
Random Signals and Applied Kalman Filtering*, 4th ed., §2.9 and §3.9):
``ẋ = −x/T + q w(t)`` with unit white noise w, driving intensity q
[unit/√s] and time constant T [s]. Its stationary standard deviation is
``σ = q √(T/2)``. It is advanced with the *exact* discretisation
``x_{k+1} = φ x_k + w_k``, ``φ = e^{−Δ/T}``, ``w_k ~ N(0, σ²(1 − φ²))``,
so the statistics do not depend on the step Δ. ``T = ∞`` gives a pure
random walk (``w_k ~ N(0, q² Δ)``).

Every process takes an explicit ``seed`` and owns its
``numpy.random.default_rng(seed)``; there is no global random state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks

FloatArray = _checks.FloatArray

_CHUNK = 256
"""Grid points generated per draw; fixed, so realisations never depend on the call pattern."""
_TOL = 1e-9


def _time_constant(where: str, value: float) -> float:
    if isinstance(value, (int, float)) and value == math.inf:
        return math.inf
    return _checks.at_least(where, value, 0.0, strict=True)


class GaussMarkov3:
    """A 3-vector first-order Gauss-Markov process on a fixed time grid.

    Args:
        intensity: driving intensity q [unit/√s] ≥ 0 of the horizontal axes.
        time_constant: T [s] > 0, or ``math.inf`` for a pure random walk.
        seed: seed of this process's own generator.
        dt: grid spacing Δ [s] > 0.
        vertical_scale: q of the z axis as a multiple of ``intensity`` (0: no
            vertical component).
        stationary_start: draw x(0) from the stationary distribution
            (default); otherwise x(0) = 0 (always so for a random walk).

    Values are generated on the grid t_k = k Δ (k ≥ 0), in fixed chunks of
    256 points, and linearly interpolated between grid points, so ``value(t)``
    depends only on the seed and t — not on how often, or in which order, it
    is called. Times before 0 are refused. Memory: 24 bytes per grid point
    (one day at Δ = 1 s is 2 MB).
    """

    def __init__(
        self,
        intensity: float,
        time_constant: float,
        *,
        seed: int | np.random.SeedSequence,
        dt: float,
        vertical_scale: float = 0.0,
        stationary_start: bool = True,
    ) -> None:
        self.intensity = _checks.at_least("intensity", intensity, 0.0)
        self.time_constant = _time_constant("time_constant", time_constant)
        self.dt = _checks.at_least("dt", dt, 0.0, strict=True)
        self.vertical_scale = _checks.at_least("vertical_scale", vertical_scale, 0.0)
        self._scale = np.array([1.0, 1.0, self.vertical_scale]) * self.intensity
        tau, step = self.time_constant, self.dt
        if math.isinf(tau):
            self._phi = 1.0
            self._w_std = self._scale * math.sqrt(step)
            self.stationary_std = math.inf if self.intensity > 0.0 else 0.0
        else:
            self._phi = math.exp(-step / tau)
            self.stationary_std = self.intensity * math.sqrt(0.5 * tau)
            self._w_std = self._scale * math.sqrt(0.5 * tau * -math.expm1(-2.0 * step / tau))
        self._rng = np.random.default_rng(seed)
        x0 = np.zeros(3)
        if stationary_start and not math.isinf(tau):
            x0 = self._rng.standard_normal(3) * self._scale * math.sqrt(0.5 * tau)
        self._x = x0
        self._chunks: list[FloatArray] = []
        self._n = 0  # grid points generated (point 0 is x0)
        self._grow(1)

    def _grow(self, n_points: int) -> None:
        """Make sure grid points 0 … n_points − 1 exist."""
        phi = self._phi
        while self._n < n_points:
            w = (self._rng.standard_normal((_CHUNK, 3)) * self._w_std).tolist()
            a, b, c = self._x.tolist()
            rows: list[tuple[float, float, float]] = []
            if self._n == 0:
                rows.append((a, b, c))
            for wa, wb, wc in w[len(rows) :]:
                a, b, c = phi * a + wa, phi * b + wb, phi * c + wc
                rows.append((a, b, c))
            self._x = np.array([a, b, c])
            self._chunks.append(np.array(rows))
            self._n += _CHUNK

    def value(self, t: float) -> FloatArray:
        """x(t), (3,), linear between grid points."""
        return np.array(self.value_floats(t))

    def value_floats(self, t: float) -> tuple[float, float, float]:
        """:meth:`value` as three floats: x_k + f (x_{k+1} − x_k) per axis, the
        same double operations as on the arrays (and a fifth of the time)."""
        if not t >= 0.0:  # also catches NaN
            raise ValueError(f"t must be ≥ 0 and finite, got {t!r}")
        if math.isinf(t):
            raise ValueError(f"t must be finite, got {t!r}")
        s = t / self.dt
        k = int(s)
        f = s - k
        chunks = self._chunks
        if f < _TOL:
            self._grow(k + 1)
            ax, ay, az = chunks[k // _CHUNK][k % _CHUNK].tolist()
            return ax, ay, az
        self._grow(k + 2)
        ax, ay, az = chunks[k // _CHUNK][k % _CHUNK].tolist()
        k += 1
        bx, by, bz = chunks[k // _CHUNK][k % _CHUNK].tolist()
        return ax + f * (bx - ax), ay + f * (by - ay), az + f * (bz - az)

    def values(self, times: ArrayLike) -> FloatArray:
        """x at each of ``times`` (T,) → (T, 3), identical to repeated :meth:`value`."""
        tq = np.asarray(times, dtype=np.float64)
        if tq.ndim != 1 or not np.all(np.isfinite(tq)) or np.any(tq < 0.0):
            raise ValueError(f"times must be a (T,) array of finite times ≥ 0, got {tq!r}")
        if tq.size == 0:
            return np.zeros((0, 3))
        s = tq / self.dt
        k = s.astype(np.int64)
        f = s - k
        self._grow(int(k.max()) + 2)
        grid = np.concatenate(self._chunks)
        f = np.where(f < _TOL, 0.0, f)[:, None]
        out: FloatArray = grid[k] + f * (grid[k + 1] - grid[k])
        return out


class _MeanPlusWalk:
    """A constant mean plus a :class:`GaussMarkov3` process."""

    def __init__(
        self,
        name: str,
        mean: ArrayLike,
        sigma_name: str,
        sigma: float,
        time_constant: float,
        seed: int | np.random.SeedSequence,
        dt: float,
        vertical_scale: float,
        stationary_start: bool,
    ) -> None:
        self.mean = np.array(_checks.vector3(f"{name}.mean", mean))
        self.mean.setflags(write=False)
        mx, my, mz = self.mean.tolist()
        self._mean = (mx, my, mz)
        self.process = GaussMarkov3(
            _checks.at_least(f"{name}.{sigma_name}", sigma, 0.0),
            _time_constant(f"{name}.time_constant", time_constant),
            seed=seed,
            dt=_checks.at_least(f"{name}.dt", dt, 0.0, strict=True),
            vertical_scale=_checks.at_least(f"{name}.vertical_scale", vertical_scale, 0.0),
            stationary_start=stationary_start,
        )

    @property
    def time_constant(self) -> float:
        return self.process.time_constant

    @property
    def dt(self) -> float:
        return self.process.dt

    @property
    def stationary_std(self) -> float:
        """Stationary 1-σ of each horizontal component around the mean [m/s]."""
        return self.process.stationary_std

    def value(self, t: float) -> FloatArray:
        """The (3,) NED velocity [m/s] at time t ≥ 0."""
        x, y, z = self.process.value_floats(t)
        mx, my, mz = self._mean
        return np.array((x + mx, y + my, z + mz))

    def values(self, times: ArrayLike) -> FloatArray:
        """(T, 3) velocities at ``times``, identical to repeated :meth:`value`."""
        out: FloatArray = self.process.values(times) + self.mean
        return out


def _intensity_from_std(std: float, time_constant: float, where: str) -> float:
    s = _checks.at_least(where, std, 0.0)
    tau = _checks.at_least("time_constant", time_constant, 0.0, strict=True)
    return s * math.sqrt(2.0 / tau)


class OceanCurrent(_MeanPlusWalk):
    """Water velocity: ``mean`` plus a slow Gauss-Markov walk (docs/vehicle-models.md,
    "Disturbances and sensing").

    Args:
        mean: (3,) NED mean current [m/s].
        walk_sigma: driving intensity q [m/s/√s] of each horizontal
            component (stationary 1-σ = q √(T/2); see :meth:`from_std`).
        time_constant: T [s] > 0 of the walk (``math.inf``: unbounded walk).
        seed: seed of the process's own generator.
        dt: grid spacing [s] on which values are generated and between which
            they are linearly interpolated (module docstring).
        vertical_scale: vertical intensity as a multiple of ``walk_sigma``.
        stationary_start: start the walk from its stationary distribution.
    """

    def __init__(
        self,
        mean: ArrayLike,
        walk_sigma: float = 0.0,
        time_constant: float = 600.0,
        *,
        seed: int | np.random.SeedSequence,
        dt: float = 1.0,
        vertical_scale: float = 0.0,
        stationary_start: bool = True,
    ) -> None:
        super().__init__(
            "OceanCurrent",
            mean,
            "walk_sigma",
            walk_sigma,
            time_constant,
            seed,
            dt,
            vertical_scale,
            stationary_start,
        )

    @classmethod
    def from_std(
        cls,
        mean: ArrayLike,
        std: float,
        time_constant: float = 600.0,
        *,
        seed: int | np.random.SeedSequence,
        dt: float = 1.0,
        vertical_scale: float = 0.0,
    ) -> OceanCurrent:
        """Specify the walk by its stationary 1-σ ``std`` [m/s] instead of q."""
        q = _intensity_from_std(std, time_constant, "OceanCurrent.std")
        return cls(mean, q, time_constant, seed=seed, dt=dt, vertical_scale=vertical_scale)


class Wind(_MeanPlusWalk):
    """Air velocity: ``mean`` plus Gauss-Markov gusts.

    Args:
        mean: (3,) NED mean wind [m/s] (the air's velocity, not the
            direction it blows from).
        gust_sigma: driving intensity q [m/s/√s] of each horizontal gust
            component (stationary 1-σ = q √(T/2); see :meth:`from_std`).
        time_constant: T [s] > 0 of the gusts.
        seed, dt, vertical_scale, stationary_start: as for :class:`OceanCurrent`.
    """

    def __init__(
        self,
        mean: ArrayLike,
        gust_sigma: float = 0.0,
        time_constant: float = 5.0,
        *,
        seed: int | np.random.SeedSequence,
        dt: float = 0.1,
        vertical_scale: float = 0.0,
        stationary_start: bool = True,
    ) -> None:
        super().__init__(
            "Wind",
            mean,
            "gust_sigma",
            gust_sigma,
            time_constant,
            seed,
            dt,
            vertical_scale,
            stationary_start,
        )

    @classmethod
    def from_std(
        cls,
        mean: ArrayLike,
        std: float,
        time_constant: float = 5.0,
        *,
        seed: int | np.random.SeedSequence,
        dt: float = 0.1,
        vertical_scale: float = 0.0,
    ) -> Wind:
        """Specify the gusts by their stationary 1-σ ``std`` [m/s] instead of q."""
        q = _intensity_from_std(std, time_constant, "Wind.std")
        return cls(mean, q, time_constant, seed=seed, dt=dt, vertical_scale=vertical_scale)


class Draws:
    """One distribution of a generator, drawn ``block`` values at a time.

    ``Draws(rng.standard_normal)`` gives the same numbers in the same order as
    ``rng.standard_normal(3)`` (or ``rng.standard_normal()``) called again and
    again, since numpy's generator fills an array value after value; per call a
    fifth of the cost. The generator runs up to a block ahead, so it must serve
    nothing else.
    """

    def __init__(self, fill: Callable[[int], FloatArray], block: int = 384) -> None:
        if not isinstance(block, int) or isinstance(block, bool) or block <= 0:
            raise ValueError(f"Draws.block must be a positive int, got {block!r}")
        self._fill = fill
        self._block = block
        self._values: list[float] = []
        self._used = 0

    def one(self) -> float:
        """The next value."""
        i = self._used
        if i == len(self._values):
            self._values = self._fill(self._block).tolist()
            i = 0
        self._used = i + 1
        return self._values[i]

    def three(self) -> tuple[float, float, float]:
        """The next three values."""
        i = self._used
        values = self._values
        if i + 3 > len(values):
            return self.one(), self.one(), self.one()
        self._used = i + 3
        return values[i], values[i + 1], values[i + 2]


class GnssNoise:
    """GNSS position error added to a true position.

    Args:
        sigma_horizontal: 1-σ error [m] of *each* horizontal axis (north,
            east); the 2-D RMS error is √2 times this.
        sigma_vertical: 1-σ error [m] of the vertical axis.
        seed: seed of this noise's own generator.
        time_constant: 0 (default) for white noise, a fresh draw per call;
            T > 0 for a first-order Gauss-Markov error with that correlation
            time (multipath and atmosphere make real receiver errors wander
            over minutes), advanced exactly between successive call times.

    Presets: :meth:`rtk` (2 cm / 4 cm, fixed RTK) and :meth:`standard`
    (1.5 m / 3 m, an autonomous single-frequency receiver); docs/vehicle-models.md
    gives σ ≈ 0.5-2 m and RTK 0.02 m.

    Realisations depend on the sequence of call times (one draw per call),
    which the caller makes deterministic — a :class:`~flexfollow.sim.links.LeaderLink`
    calls once per sample. For correlated noise, calls must not go back in
    time; a repeated time returns the same error.
    """

    def __init__(
        self,
        sigma_horizontal: float,
        sigma_vertical: float,
        *,
        seed: int | np.random.SeedSequence,
        time_constant: float = 0.0,
    ) -> None:
        self.sigma_horizontal = _checks.at_least(
            "GnssNoise.sigma_horizontal", sigma_horizontal, 0.0
        )
        self.sigma_vertical = _checks.at_least("GnssNoise.sigma_vertical", sigma_vertical, 0.0)
        self.time_constant = _checks.at_least("GnssNoise.time_constant", time_constant, 0.0)
        self._sigma = (self.sigma_horizontal, self.sigma_horizontal, self.sigma_vertical)
        self._draw = Draws(np.random.default_rng(seed).standard_normal).three
        self._err: tuple[float, float, float] | None = None
        self._t_last = -math.inf

    @classmethod
    def rtk(cls, *, seed: int | np.random.SeedSequence, time_constant: float = 0.0) -> GnssNoise:
        """Fixed RTK: 0.02 m horizontal, 0.04 m vertical (1-σ per axis)."""
        return cls(0.02, 0.04, seed=seed, time_constant=time_constant)

    @classmethod
    def standard(
        cls, *, seed: int | np.random.SeedSequence, time_constant: float = 0.0
    ) -> GnssNoise:
        """Autonomous GNSS: 1.5 m horizontal, 3.0 m vertical (1-σ per axis)."""
        return cls(1.5, 3.0, seed=seed, time_constant=time_constant)

    def error(self, t: float) -> tuple[float, float, float]:
        """Draw (or advance to ``t``) the error (3,) [m] and return it."""
        if not math.isfinite(t):
            raise ValueError(f"GnssNoise t must be finite, got {t!r}")
        sx, sy, sz = self._sigma
        n = self._draw
        if self.time_constant == 0.0:
            a, b, c = n()
            return a * sx, b * sy, c * sz
        if self._err is None:
            a, b, c = n()
            self._err = (a * sx, b * sy, c * sz)
        elif t < self._t_last:
            raise ValueError(
                f"GnssNoise t must not decrease for correlated noise, got {t!r} "
                f"after {self._t_last!r}"
            )
        elif t > self._t_last:
            phi = math.exp(-(t - self._t_last) / self.time_constant)
            k = math.sqrt(-math.expm1(-2.0 * (t - self._t_last) / self.time_constant))
            a, b, c = n()
            ex, ey, ez = self._err
            self._err = (phi * ex + k * sx * a, phi * ey + k * sy * b, phi * ez + k * sz * c)
        self._t_last = t
        return self._err

    def apply(self, t: float, position: ArrayLike | Sequence[float]) -> FloatArray:
        """``position`` (3,) NED [m] plus the error at ``t``."""
        px, py, pz = _checks.vector3("GnssNoise.apply position", position)
        ex, ey, ez = self.error(t)
        return np.array((px + ex, py + ey, pz + ez))
