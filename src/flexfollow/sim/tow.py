"""Sweep-cable tow between two surface vehicles: a lumped-mass floating line.

Two vehicles (the paper's USV pair pulling a mine sweep, Sec. III-B.1,
Fig. 1d) are joined at their tow points by an elastic line of unstretched
length L. The line is a chain of ``nodes`` point masses joined by n + 1
equal segments (unstretched length l₀ = L / (n + 1)); the two outer ends are
the vehicles' tow points. It is the lumped-mass line of MoorDyn (M. Hall and
A. Goupee 2015, "Validation of a lumped-mass mooring line model with DeepCwind
semisubmersible model test data", *Ocean Engineering* 104:590-603; the
MoorDyn documentation, moordyn.readthedocs.io, for the input conventions EA,
BA, C_dn, C_an) reduced to the horizontal plane.

**Why lumped mass and not a massless chord.** A sweep towed by two boats
side by side is dominated by the water drag on its bight, which trails
astern and pulls both hulls *astern and inward*. A massless straight line
between the tow points has no bight: its drag can only be a guess split
between the hulls, and it cannot show the line streaming astern, going
slack in a turn or snatching taut. A few nodes (default 5) capture the bight
at a cost of ≈ 11 µs per derivative call (≈ 50 µs per RK4 step of the line;
measured with 5 nodes in plain float math, which beats numpy at this size).

**Plane.** The sweep floats (floats and electrode sections carry its
weight), so the line lives in the horizontal plane: only north/east are
modelled, the z of the tow points is ignored and the end forces have z = 0.
Not valid for a submerged tow (an AUV's line hangs in the water column).

**Segments** (per segment between nodes i and i + 1, chord vector Δr,
length l, unit tangent t = Δr / l, elongation rate l̇ = t·Δv)::

    T = max(0, (EA / l₀)(l − l₀) + (BA / l₀) l̇)   if l > l₀, else 0

EA [N] is the axial stiffness, BA [N s] the internal (structural) damping
(MoorDyn's convention: strain-rate coefficient, segment damping BA / l₀).
A slack segment carries nothing and the damping can never push. For the
whole line taut and evenly stretched this is T = k s + c ṡ with
k = EA / L [N/m] (:attr:`SweepCable.axial_stiffness`), c = BA / L [N s/m]
(:attr:`SweepCable.axial_damping`) and s = Σ(l − l₀) the stretch.

**Water drag** (Morison, drag part only) at each node, as MoorDyn does:
from the node's velocity through the water w = v_i − v_c, split along the
node's tangent q (the mean of its two segment directions; the end segment's
at a tow point) into w_t = (w·q̂) q̂ and w_n = w − w_t::

    D_i = −½ ρ C_dn d ℓ_i |w_n| w_n − ½ ρ C_t π d ℓ_i |w_t| w_t

(normal drag on the projected area d ℓ, tangential skin friction on the
wetted surface π d ℓ), ℓ_i = l₀ at an interior node and l₀ / 2 at each tow
point; the tow points' share goes to the vehicles. Drag at the nodes, not at
segment centres, is what damps the zig-zag mode of adjacent nodes swinging
in anti-phase across the line (MoorDyn docs, "Model structure": every
segment's mean velocity is zero in that mode).

**Nodes.** The line's mass μ L and normal added mass C_an ρ (π d² / 4) L
are shared equally by the n interior nodes (the half segments at the ends
are *not* lumped into the hulls, so the total inertia of the line is kept
and the vehicle models are untouched). The added mass acts normal to the
local tangent only (the mean of the two adjacent segment directions)::

    a = F_q / m + F_⊥ / (m + m_a),   m = μ L / n,  m_a = C_an ρ π d² L / (4 n)

**End forces.** The NED force on vehicle A is T₀ t₀ + D_A (the first
segment's tension towards node 1 plus the drag of the half segment at A);
likewise for B. Momentum balance of the line: F_A + F_B + Σ m a = Σ D
(with the added mass counted in m where it applies). Reported tension: the
tension of the end segment at each vehicle (what a load cell in the bridle
reads); reported stretch: Σ max(0, l − l₀) over the segments [m].

**Stiffness and time step.** RK4 at the simulator's 0.05 s is stable only
while the fastest modes are resolved. Two limits matter:

* the highest axial mode of the chain (adjacent nodes in anti-phase):
  ω ≈ √(4 sin²(nπ / (2n + 2)) · (EA / l₀) / m) (MoorDyn docs,
  "Troubleshooting": the segment-vibration mode);
* the drag time constant of a node moving at speed |w| through the water:
  (m + m_a) / (ρ C_dn d l₀ |w|) — a thin light line reaches its terminal
  velocity in milliseconds.

:meth:`SweepCable.max_step` returns the largest stable RK4 step for both.
A bare 10 mm rope (EA ≥ 2·10⁴ N, 0.07 kg/m) would need a step of a few
milliseconds; the default :meth:`SweepCable.otter_sweep` is chosen so that
0.05 s is stable with margin: max_step is 0.077 s up to 3 m/s (the Otter's
top speed), 0.073 s at 4 m/s. A world stepping a line beyond its max_step
must sub-step the line (several :func:`cable_rk4_step` calls per step,
each with the ends advanced to its start).

**Coupling with the vehicles.** The world computes the tow forces from the
states at t and holds them over the step (``Environment.force``), then
advances each vehicle with :func:`~flexfollow.sim.integrate.stepper` and
the line with :func:`cable_rk4_step`, whose end points move at constant
velocity over the step. :func:`rk4_step_towed_pair` advances two vehicle
models and the line as one RK4 system (the end forces re-evaluated at every
stage), the reference this partitioned scheme is tested against.

State vector of the line (``4 n`` floats): the n node positions, then the
n node velocities, north/east interleaved::

    [N₁, E₁, N₂, E₂, …, N_n, E_n, v_N₁, v_E₁, …, v_Nn, v_En]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from flexfollow import _checks
from flexfollow.vehicles.base import CALM, Environment, VehicleModel

FloatArray = _checks.FloatArray

__all__ = [
    "CableForces",
    "SweepCable",
    "TowPoint",
    "cable_derivative",
    "cable_forces",
    "cable_rk4_step",
    "initial_nodes",
    "rk4_step_towed_pair",
    "tow_point_motion",
]

_EPS = 1e-9
"""Segment length [m] below which its direction is undefined (treated as slack, all drag normal)."""


@dataclass(frozen=True)
class SweepCable:
    """A floating elastic sweep line, lumped into ``nodes`` interior masses.

    Attributes:
        length: unstretched length L [m].
        stiffness: axial stiffness EA [N] (the whole line: k = EA / L [N/m]).
        damping: internal axial damping BA [N s] (strain-rate coefficient,
            MoorDyn's convention; the whole line: c = BA / L [N s/m]). Acts
            only on taut segments and never makes the tension negative.
        diameter: hydrodynamic diameter d [m] (drag and added mass).
        mass_per_length: μ [kg/m], line plus its floats and electrode sections.
        nodes: number n ≥ 1 of interior nodes (n + 1 segments).
        drag_coefficient: normal drag coefficient C_dn [-] on the projected area d l.
        tangential_drag_coefficient: skin-friction coefficient C_t [-] on the
            wetted surface π d l.
        added_mass_coefficient: normal added-mass coefficient C_an [-].
        water_density: ρ [kg/m³].
        source: where the numbers come from.
    """

    length: float
    stiffness: float
    damping: float
    diameter: float
    mass_per_length: float
    nodes: int = 5
    drag_coefficient: float = 1.2
    tangential_drag_coefficient: float = 0.01
    added_mass_coefficient: float = 1.0
    water_density: float = 1025.0
    source: str = ""
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        w = "SweepCable."
        for name in ("length", "stiffness", "diameter", "mass_per_length", "water_density"):
            put(name, _checks.at_least(w + name, getattr(self, name), 0.0, strict=True))
        for name in (
            "damping",
            "drag_coefficient",
            "tangential_drag_coefficient",
            "added_mass_coefficient",
        ):
            put(name, _checks.at_least(w + name, getattr(self, name), 0.0))
        n = self.nodes
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"{w}nodes must be an integer ≥ 1, got {n!r}")
        put("nodes", int(n))
        put("source", str(self.source))
        n = self.nodes
        l0 = self.length / (n + 1)
        m = self.mass_per_length * self.length / n
        ma = (
            self.added_mass_coefficient
            * self.water_density
            * math.pi
            * self.diameter**2
            / 4.0
            * self.length
            / n
        )
        rho, d = self.water_density, self.diameter
        put(
            "_k",
            (
                float(n),
                l0,
                self.stiffness / l0,  # segment stiffness [N/m]
                self.damping / l0,  # segment damping [N s/m]
                0.5 * rho * self.drag_coefficient * d * l0,  # normal drag factor [kg/m]
                0.5 * rho * self.tangential_drag_coefficient * math.pi * d * l0,  # tangential
                1.0 / m,
                1.0 / (m + ma),
            ),
        )

    # ------------------------------------------------------------------ derived

    @property
    def segment_length(self) -> float:
        """Unstretched segment length l₀ = L / (n + 1) [m]."""
        return self.length / (self.nodes + 1)

    @property
    def node_mass(self) -> float:
        """Structural mass of one interior node μ L / n [kg]."""
        return self.mass_per_length * self.length / self.nodes

    @property
    def node_added_mass(self) -> float:
        """Normal added mass of one interior node C_an ρ π d² L / (4 n) [kg]."""
        return 1.0 / self._k[7] - 1.0 / self._k[6]

    @property
    def axial_stiffness(self) -> float:
        """k = EA / L [N/m]: tension per metre of stretch of the whole taut line."""
        return self.stiffness / self.length

    @property
    def axial_damping(self) -> float:
        """c = BA / L [N s/m]: tension per m/s of stretch rate of the whole taut line."""
        return self.damping / self.length

    def _axial_mode(self) -> tuple[float, float]:
        """(ω [rad/s], ζ [-]) of the highest axial mode, vehicle ends held fixed."""
        n = self.nodes
        s2 = 4.0 * math.sin(n * math.pi / (2.0 * n + 2.0)) ** 2
        _, _, ks, cs, *_ = self._k
        m = self.node_mass
        omega = math.sqrt(s2 * ks / m)
        return omega, s2 * cs / (2.0 * m * omega)

    @property
    def axial_frequency(self) -> float:
        """ω [rad/s] of the highest axial (segment-vibration) mode, ends held."""
        return self._axial_mode()[0]

    @property
    def axial_damping_ratio(self) -> float:
        """ζ [-] of the highest axial mode (MoorDyn advises ζ approaching 1)."""
        return self._axial_mode()[1]

    def max_step(self, speed: float) -> float:
        """Largest RK4 step [s] that is stable for this line at relative water
        speed ``speed`` [m/s] (the smaller of the axial-mode and drag limits).

        Linearised: the highest axial mode m s² + c s + k = 0 (ends held) and
        a node's normal drag, s = −ρ C_dn d l₀ |w| / (m + m_a). The RK4
        amplification 1 + z + z²/2 + z³/6 + z⁴/24 must stay within the unit
        circle for z = s Δt.
        """
        u = _checks.at_least("max_step.speed", speed, 0.0)
        omega, zeta = self._axial_mode()
        if zeta < 1.0:
            roots = [complex(-zeta * omega, omega * math.sqrt(1.0 - zeta * zeta))]
        else:
            q = omega * math.sqrt(zeta * zeta - 1.0)
            roots = [complex(-zeta * omega - q, 0.0)]
        drag = 2.0 * self._k[4] * u * self._k[7]
        if drag > 0.0:
            roots.append(complex(-drag, 0.0))

        def stable(dt: float) -> bool:
            for s in roots:
                z = s * dt
                if abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))) > 1.0 + 1e-12:
                    return False
            return True

        lo, hi = 0.0, 1.0
        while stable(hi):
            lo, hi = hi, 2.0 * hi
            if hi > 1e6:
                return math.inf
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if stable(mid):
                lo = mid
            else:
                hi = mid
        return lo

    # ------------------------------------------------------------------ sets

    @classmethod
    def otter_sweep(cls) -> SweepCable:
        """A 30 m floating sweep for a pair of Otter USVs (≈ 15-25 m apart).

        Assumptions, not a measured product (the paper gives no cable data):

        * L = 30 m, d = 10 mm: a light synthetic sweep line. Towed at 1 m/s
          by two hulls 20 m apart its bight draws 76 N (a line 20 m wide
          square to the flow would draw ½ · 1025 · 1.2 · 0.01 · 20 · 1² =
          123 N), 38 N astern on each hull; an Otter has ≈ 240 N of
          bollard pull and 78 N of hull drag at 1 m/s, so the pair can sweep
          at ≈ 1-1.5 m/s.
        * C_dn = 1.2: smooth circular cylinder, subcritical Reynolds number
          (Re = U d / ν ≈ 10⁴; Hoerner 1965, *Fluid-Dynamic Drag*, Ch. 3;
          DNV-RP-C205 §6); C_t = 0.01 on the wetted surface (the ITTC-57
          plate line gives 0.003 at Re_l ≈ 5·10⁶; a braided rope is rough);
          C_an = 1 (circular cylinder, potential flow).
        * μ = 1.0 kg/m: the line (≈ 0.07 kg/m) plus floats and electrode
          sections averaged along it. It also sets the drag time constant
          (m + m_a)/(ρ C_dn d l₀ |w|) ≥ 30 ms at 3 m/s, which RK4 resolves at
          0.05 s; a bare line would need millisecond steps.
        * EA = 10 kN: the *effective* stiffness of the line in series with an
          elastic snubber (as towing practice uses against snatch loads); a
          10 mm rope alone is stiffer (roughly 10⁴-10⁵ N for nylon or
          polyester, 10⁶ N for HMPE). k = EA/L = 333 N/m, i.e. 0.6 m of
          stretch at 200 N. Softer than the rope so that the highest axial
          mode (35 rad/s with 5 nodes) is stable at 0.05 s (ω Δt = 1.8 <
          2√2); :meth:`max_step` gives 0.077 s up to 3 m/s.
        * BA = 400 N s: ζ ≈ 0.7 on that artificial segment mode (MoorDyn
          advises damping it towards critical); the whole line's damping is
          c = BA/L ≈ 13 N s/m.
        """
        return cls(
            length=30.0,
            stiffness=10_000.0,
            damping=400.0,
            diameter=0.010,
            mass_per_length=1.0,
            nodes=5,
            drag_coefficient=1.2,
            tangential_drag_coefficient=0.01,
            added_mass_coefficient=1.0,
            water_density=1025.0,
            source=(
                "Assumed 30 m floating sweep for an Otter pair: 10 mm line, 1.0 kg/m with floats "
                "and electrodes, effective EA 10 kN (line + snubber), BA 400 N s; C_dn 1.2 "
                "(Hoerner 1965), C_t 0.01, C_an 1; lumped-mass model after MoorDyn "
                "(Hall & Goupee 2015)"
            ),
        )


class TowPoint(NamedTuple):
    """Where a line is attached: NED position [m] and velocity over ground [m/s]."""

    position: FloatArray
    velocity: FloatArray


class CableForces(NamedTuple):
    """The line's loads and state at one instant (NED, SI).

    Attributes:
        force_a, force_b: (3,) NED force [N] on vehicle A / B at its tow point
            (z = 0); what goes into ``Environment.force``.
        tension_a, tension_b: tension [N] of the end segment at A / B.
        tension_max: the largest segment tension [N].
        stretch: Σ max(0, l − l₀) over the segments [m].
        chord: distance between the two tow points [m] (horizontal).
        drag: (3,) total water drag on the line [N] (z = 0).
    """

    force_a: FloatArray
    force_b: FloatArray
    tension_a: float
    tension_b: float
    tension_max: float
    stretch: float
    chord: float
    drag: FloatArray


def tow_point_motion(
    position: Any, velocity: Any, heading: float, yaw_rate: float, tow_point: Any
) -> TowPoint:
    """World position and velocity of a body-frame tow point (planar yaw only).

    p = r + R_z(ψ) b and v = ṙ + ω × (R_z(ψ) b) with ω = (0, 0, r) in NED
    (z down, so ω × a = (−r a_E, r a_N, 0)); roll and pitch are ignored.

    Args:
        position: (3,) NED position of the body origin [m].
        velocity: (3,) NED velocity over ground of the body origin [m/s].
        heading: ψ [rad], clockwise from north.
        yaw_rate: r [rad/s].
        tow_point: (3,) body-frame offset b [m] (x forward, y starboard, z down).
    """
    pn, pe, pd = _checks.vector3("tow_point_motion.position", position)
    vn, ve, vd = _checks.vector3("tow_point_motion.velocity", velocity)
    psi = _checks.finite("tow_point_motion.heading", heading)
    r = _checks.finite("tow_point_motion.yaw_rate", yaw_rate)
    bx, by, bz = _checks.vector3("tow_point_motion.tow_point", tow_point)
    c, s = math.cos(psi), math.sin(psi)
    an = c * bx - s * by
    ae = s * bx + c * by
    return TowPoint(
        np.array([pn + an, pe + ae, pd + bz]),
        np.array([vn - r * ae, ve + r * an, vd]),
    )


def _xy(where: str, value: Any) -> tuple[float, float]:
    """North/east of a (3,) vector (fast path for float64 arrays)."""
    if isinstance(value, np.ndarray) and value.shape == (3,):
        a, b, _ = value.tolist()
        return float(a), float(b)
    a, b, _ = _checks.vector3(where, value)
    return a, b


_Ends = tuple[float, float, float, float, float, float, float, float]


def _ends(endpoint_a: Any, endpoint_b: Any) -> _Ends:
    pa, va = endpoint_a
    pb, vb = endpoint_b
    return (
        *_xy("endpoint_a.position", pa),
        *_xy("endpoint_a.velocity", va),
        *_xy("endpoint_b.position", pb),
        *_xy("endpoint_b.velocity", vb),
    )


def _state(x: Any, n: int) -> list[float]:
    if isinstance(x, np.ndarray):
        if x.shape != (4 * n,):
            raise ValueError(f"nodes_state must have shape ({4 * n},), got shape {x.shape}")
        out: list[float] = x.tolist()
        return out
    out = [float(v) for v in x]
    if len(out) != 4 * n:
        raise ValueError(f"nodes_state must have {4 * n} entries, got {len(out)}")
    return out


def _line(
    x: list[float],
    an: float,
    ae: float,
    avn: float,
    ave: float,
    bn: float,
    be: float,
    bvn: float,
    bve: float,
    cn: float,
    ce: float,
    k: tuple[float, ...],
    report: bool,
) -> tuple[list[float], tuple[float, ...]]:
    """Node accelerations and end loads of the line (the model's core, float math).

    Returns ([aN₁, aE₁, …], (F_A,N, F_A,E, F_B,N, F_B,E, T_A, T_B, T_max,
    stretch, D_N, D_E)); the stretch, T_max and drag entries are 0 unless
    ``report``.
    """
    nf, l0, ks, cs, qn, qt, im, ima = k
    n = int(nf)
    two_n = 2 * n
    # Nodes 0 (A), 1..n (interior), n + 1 (B): positions and velocities.
    pn = [an, *x[0:two_n:2], bn]
    pe = [ae, *x[1:two_n:2], be]
    vn = [avn, *x[two_n::2], bvn]
    ve = [ave, *x[two_n + 1 :: 2], bve]
    fn = [0.0] * (n + 2)
    fe = [0.0] * (n + 2)
    tn_ = [0.0] * (n + 1)
    te_ = [0.0] * (n + 1)
    tens = [0.0] * (n + 1)
    stretch = 0.0
    # Segments: tension along the chord, only while taut, never pushing.
    for j in range(n + 1):
        dn = pn[j + 1] - pn[j]
        de = pe[j + 1] - pe[j]
        length = math.sqrt(dn * dn + de * de)
        if length > _EPS:
            ut = dn / length
            ue = de / length
            tn_[j] = ut
            te_[j] = ue
            ext = length - l0
            if ext > 0.0:
                tension = ks * ext + cs * ((vn[j + 1] - vn[j]) * ut + (ve[j + 1] - ve[j]) * ue)
                if tension > 0.0:
                    tens[j] = tension
                    fn[j] += tension * ut
                    fe[j] += tension * ue
                    fn[j + 1] -= tension * ut
                    fe[j + 1] -= tension * ue
                stretch += ext
    # Nodes: Morison drag on the line length each represents (l₀ inside, l₀/2
    # at the ends), with the node's tangent; then the interior accelerations.
    acc = [0.0] * two_n
    dim = im - ima
    dn_sum = de_sum = 0.0
    for i in range(n + 2):
        if i == 0:
            qn_, qe_, half = tn_[0], te_[0], 0.5
        elif i == n + 1:
            qn_, qe_, half = tn_[n], te_[n], 0.5
        else:
            qn_, qe_, half = tn_[i - 1] + tn_[i], te_[i - 1] + te_[i], 1.0
        q2 = qn_ * qn_ + qe_ * qe_
        wn = vn[i] - cn
        we = ve[i] - ce
        if q2 > 1e-12:
            wt = (wn * qn_ + we * qe_) / q2
            wtn = wt * qn_
            wte = wt * qe_
            wnn = wn - wtn
            wne = we - wte
            gn = half * qn * math.sqrt(wnn * wnn + wne * wne)
            gt = half * qt * math.sqrt(wtn * wtn + wte * wte)
            drn = -(gn * wnn + gt * wtn)
            dre = -(gn * wne + gt * wte)
        else:  # no defined direction (bunched): all drag as normal drag
            g = half * qn * math.sqrt(wn * wn + we * we)
            drn = -g * wn
            dre = -g * we
        f_n = fn[i] + drn
        f_e = fe[i] + dre
        fn[i] = f_n
        fe[i] = f_e
        if report:
            dn_sum += drn
            de_sum += dre
        if 0 < i <= n:  # added mass normal to the local tangent only
            if q2 > 1e-12:
                along = (f_n * qn_ + f_e * qe_) / q2 * dim
                acc[2 * i - 2] = f_n * ima + along * qn_
                acc[2 * i - 1] = f_e * ima + along * qe_
            else:
                acc[2 * i - 2] = f_n * ima
                acc[2 * i - 1] = f_e * ima
    t_max = max(tens) if report else 0.0
    loads = (fn[0], fe[0], fn[n + 1], fe[n + 1], tens[0], tens[n], t_max, stretch, dn_sum, de_sum)
    return acc, loads


def cable_derivative(
    t: float,
    nodes_state: FloatArray,
    endpoint_a: TowPoint | tuple[Any, Any],
    endpoint_b: TowPoint | tuple[Any, Any],
    current: Any,
    p: SweepCable,
) -> FloatArray:
    """ẋ of the line's node states (see the module docstring for the layout).

    Args:
        t: time [s] (unused: the model is time-invariant).
        nodes_state: (4 n,) node positions then velocities (north/east).
        endpoint_a, endpoint_b: (position, velocity) of the two tow points,
            NED (3,) each (z ignored), e.g. from :func:`tow_point_motion`.
        current: (3,) NED water velocity [m/s] (z ignored).
        p: the line.

    Returns:
        (4 n,) time derivative. Pure: the arguments are not modified.
    """
    k = p._k
    n = p.nodes
    x = _state(nodes_state, n)
    cn, ce = _xy("current", current)
    acc, _ = _line(x, *_ends(endpoint_a, endpoint_b), cn, ce, k, False)
    return np.array(x[2 * n :] + acc)


def cable_forces(
    nodes_state: FloatArray,
    endpoint_a: TowPoint | tuple[Any, Any],
    endpoint_b: TowPoint | tuple[Any, Any],
    current: Any,
    p: SweepCable,
) -> CableForces:
    """End forces on the two vehicles, tensions, stretch and drag of the line.

    Same arguments as :func:`cable_derivative` (without t).
    """
    x = _state(nodes_state, p.nodes)
    cn, ce = _xy("current", current)
    ends = _ends(endpoint_a, endpoint_b)
    _, (fan, fae, fbn, fbe, ta, tb, tmax, stretch, dn, de) = _line(x, *ends, cn, ce, p._k, True)
    return CableForces(
        force_a=np.array([fan, fae, 0.0]),
        force_b=np.array([fbn, fbe, 0.0]),
        tension_a=ta,
        tension_b=tb,
        tension_max=tmax,
        stretch=stretch,
        chord=math.hypot(ends[4] - ends[0], ends[5] - ends[1]),
        drag=np.array([dn, de, 0.0]),
    )


def cable_rk4_step(
    t: float,
    nodes_state: FloatArray,
    endpoint_a: TowPoint | tuple[Any, Any],
    endpoint_b: TowPoint | tuple[Any, Any],
    current: Any,
    p: SweepCable,
    dt: float,
) -> FloatArray:
    """One RK4 step of the line with its ends moving at constant velocity.

    The tow points start at ``endpoint_a/b`` at t and move with their
    velocity over [t, t + dt] (the partner of holding the tow force on the
    vehicles over the step); the current is held.
    """
    h = _checks.at_least("cable_rk4_step.dt", dt, 0.0, strict=True)
    k = p._k
    n = p.nodes
    two_n = 2 * n
    x = _state(nodes_state, n)
    an, ae, avn, ave, bn, be, bvn, bve = _ends(endpoint_a, endpoint_b)
    cn, ce = _xy("current", current)

    def f(xs: list[float], tau: float) -> list[float]:
        acc, _ = _line(
            xs,
            an + avn * tau,
            ae + ave * tau,
            avn,
            ave,
            bn + bvn * tau,
            be + bve * tau,
            bvn,
            bve,
            cn,
            ce,
            k,
            False,
        )
        return xs[two_n:] + acc

    h2 = 0.5 * h
    k1 = f(x, 0.0)
    k2 = f([a + h2 * b for a, b in zip(x, k1, strict=True)], h2)
    k3 = f([a + h2 * b for a, b in zip(x, k2, strict=True)], h2)
    k4 = f([a + h * b for a, b in zip(x, k3, strict=True)], h)
    h6 = h / 6.0
    return np.array(
        [
            a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
            for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
        ]
    )


def initial_nodes(
    point_a: Any,
    point_b: Any,
    p: SweepCable,
    *,
    bight: Any = None,
    velocity: Any = (0.0, 0.0, 0.0),
) -> FloatArray:
    """A node state with the line laid between two tow-point positions, at rest
    relative to ``velocity``.

    If the tow points are at least L apart, or ``bight`` is None, the nodes
    are spaced evenly on the chord (stretched, or slack and bunched).
    Otherwise the line is laid as a circular arc of length L bulging towards
    ``bight`` (a (3,) NED direction, e.g. (−1, 0, 0) for a bight astern of a
    pair heading north; only its part normal to the chord counts), with
    equal arc length between nodes, so every segment is just slack.

    Args:
        point_a, point_b: (3,) NED positions of the tow points [m] (z ignored).
        p: the line.
        bight: (3,) NED direction the bight bulges to, or None.
        velocity: (3,) NED velocity [m/s] given to every node.
    """
    an, ae = _xy("initial_nodes.point_a", _checks.vector("initial_nodes.point_a", point_a))
    bn, be = _xy("initial_nodes.point_b", _checks.vector("initial_nodes.point_b", point_b))
    vn, ve, _ = _checks.vector3("initial_nodes.velocity", velocity)
    n = p.nodes
    cn_, ce_ = bn - an, be - ae
    chord = math.hypot(cn_, ce_)
    pos: list[float] = []
    normal: tuple[float, float] | None = None
    if bight is not None and 0.0 < chord < p.length:
        gn, ge, _ = _checks.vector3("initial_nodes.bight", bight)
        un, ue = cn_ / chord, ce_ / chord
        side = -ue * gn + un * ge  # component of the bight along the left normal (−u_E, u_N)
        if side == 0.0:
            raise ValueError(
                f"initial_nodes.bight must not be parallel to the chord, got {bight!r}"
            )
        sgn = 1.0 if side > 0.0 else -1.0
        normal = (-ue * sgn, un * sgn)
    if normal is None:
        for i in range(1, n + 1):
            s = i / (n + 1)
            pos += [an + s * cn_, ae + s * ce_]
    else:
        # Half angle x of the arc: sin(x) / x = chord / L, x ∈ (0, π).
        ratio = chord / p.length
        lo, hi = 0.0, math.pi
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if math.sin(mid) / mid > ratio:
                lo = mid
            else:
                hi = mid
        half = 0.5 * (lo + hi)
        radius = p.length / (2.0 * half)
        un, ue = cn_ / chord, ce_ / chord
        hn, he = normal
        mn, me = an + 0.5 * cn_, ae + 0.5 * ce_
        on, oe = mn - hn * radius * math.cos(half), me - he * radius * math.cos(half)
        for i in range(1, n + 1):
            alpha = -half + 2.0 * half * i / (n + 1)
            sa, ca = math.sin(alpha), math.cos(alpha)
            pos += [on + radius * (un * sa + hn * ca), oe + radius * (ue * sa + he * ca)]
    return np.array(pos + [vn, ve] * n)


def _ends_of(
    model: VehicleModel, x: FloatArray, env: Environment
) -> tuple[float, float, float, float]:
    s = model.observe(x, env)
    pn, pe, _ = s.position.tolist()
    vn, ve, _ = s.velocity.tolist()
    bx, by, _ = model.tow_point.tolist()
    c, sn = math.cos(s.heading), math.sin(s.heading)
    r = s.yaw_rate
    an = c * bx - sn * by
    ae = sn * bx + c * by
    return pn + an, pe + ae, vn - r * ae, ve + r * an


def rk4_step_towed_pair(
    model_a: VehicleModel,
    x_a: FloatArray,
    u_a: FloatArray,
    model_b: VehicleModel,
    x_b: FloatArray,
    u_b: FloatArray,
    nodes_state: FloatArray,
    p: SweepCable,
    t: float,
    dt: float,
    env: Environment = CALM,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One RK4 step of two vehicles and the line between them as one system.

    The tow forces are re-evaluated at every RK4 stage from the stage states
    (added to ``env.force``); u_a, u_b and ``env`` are held over the step.
    Returns the new (x_a, x_b, nodes_state).
    """
    h = _checks.at_least("rk4_step_towed_pair.dt", dt, 0.0, strict=True)
    k = p._k
    n = p.nodes
    two_n = 2 * n
    cn, ce = _xy("env.current", env.current)
    fn0, fe0, fd0 = env.force.tolist()

    def f(
        tt: float, xa: FloatArray, xb: FloatArray, xc: list[float]
    ) -> tuple[FloatArray, FloatArray, list[float]]:
        a = _ends_of(model_a, xa, env)
        b = _ends_of(model_b, xb, env)
        acc, loads = _line(xc, *a, *b, cn, ce, k, False)
        env_a = Environment(
            current=env.current,
            wind=env.wind,
            force=np.array([fn0 + loads[0], fe0 + loads[1], fd0]),
        )
        env_b = Environment(
            current=env.current,
            wind=env.wind,
            force=np.array([fn0 + loads[2], fe0 + loads[3], fd0]),
        )
        return (
            model_a.derivative(tt, xa, u_a, env_a),
            model_b.derivative(tt, xb, u_b, env_b),
            xc[two_n:] + acc,
        )

    xc = _state(nodes_state, n)
    h2 = 0.5 * h
    a1, b1, c1 = f(t, x_a, x_b, xc)
    a2, b2, c2 = f(
        t + h2, x_a + h2 * a1, x_b + h2 * b1, [q + h2 * w for q, w in zip(xc, c1, strict=True)]
    )
    a3, b3, c3 = f(
        t + h2, x_a + h2 * a2, x_b + h2 * b2, [q + h2 * w for q, w in zip(xc, c2, strict=True)]
    )
    a4, b4, c4 = f(
        t + h, x_a + h * a3, x_b + h * b3, [q + h * w for q, w in zip(xc, c3, strict=True)]
    )
    h6 = h / 6.0
    return (
        x_a + h6 * (a1 + 2.0 * (a2 + a3) + a4),
        x_b + h6 * (b1 + 2.0 * (b2 + b3) + b4),
        np.array(
            [
                q + h6 * (w1 + 2.0 * (w2 + w3) + w4)
                for q, w1, w2, w3, w4 in zip(xc, c1, c2, c3, c4, strict=True)
            ]
        ),
    )
