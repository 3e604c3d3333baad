"""Independent baseline friction models: the Patton–Nitschke–Heywood and Sandoval–Heywood component
correlations and a Chen–Flynn fit, for cross-checking the T18 model and for 1-D engine codes.

**Patton, Nitschke & Heywood (PNH)**, "Development and evaluation of a friction model for spark-ignition
engines", SAE 890836 (1989), and its revision by **Sandoval & Heywood**, "An improved friction model for
spark-ignition engines", SAE 2003-01-0725 (2003; full expression in D. Sandoval, B.S. thesis, MIT 2002,
App. A-2). Each component's FMEP is a sum of scaling-law terms in the correlation's own units (FMEP kPa;
bore B, stroke S, bearing diameter D_b and length L_b, valve lift L_v in mm; speed N in rpm; mean piston
speed U_p in m/s; n_c cylinders; b(N) = 1 + N_b/N the boundary-friction speed function):

- crankshaft: seals 1.22e5·D_b/(B² S n_c); main bearings (hydrodynamic) 3.03e-4·N D_b³ L_b n_b/(B² S n_c);
  turbulent dissipation of the oil pumped through the bearings 1.35e-10·D_b² N² n_b/n_c;
- reciprocating: piston skirt 2.94e2·U_p/B; ring tension 4.06e4·b(N)/B²; connecting-rod bearings as the
  main-bearing term with the rod-bearing size; gas-pressure loading of the rings
  6.89·(p_in/p_a)·[0.088 r_c + 0.182 r_c^(1.33 − K U_p)], K = 2.38e-2 s/m;
- valve train: camshaft bearings 244·N n_cb/(B² S n_c) + cam seals 4.12; flat follower C_ff b(N) n_v/(S n_c)
  *or* roller follower C_rf N n_v/(S n_c); oscillating hydrodynamic C_oh L_v^1.5 N^0.5 n_v/(B S n_c);
  oscillating mixed C_om b(N) L_v n_v/(S n_c), the C's per valve-train layout (`VALVETRAIN`);
- auxiliaries (oil and water pump, non-charging alternator): a₀ + a₁N + a₂N² (`AUXILIARIES`, selectable).

The two forms (`FORMS`) differ in: N_b = 1000 rpm (PNH) → 500 rpm (Sandoval); the hydrodynamic terms
(main and rod bearings, skirt, cam bearings, oscillating hydrodynamic) and the 0.088·r_c gas-loading
term × √(μ/μ₀) (Sandoval); the gas-loading exponent 1.33 − 2K·U_p (Sandoval, smoother liners).
Sandoval's ring-tension and roughness factors (F_t/F_t0, C_r) are 1 here.

Provenance (read before relying on a number). Neither SAE paper nor the thesis could be read while
writing this module; the values are those on which four independent open-source transcriptions agree,
two of which state that they were read off the rendered scan of Sandoval's thesis (eqs. 7–11, Table 4.2,
App. A-2). Each coefficient's source is given beside it ("T4.2": thesis Table 4.2 as transcribed; "4/4":
all four transcriptions agree). Conflicts that remain: the roller coefficient of the OHV row is printed
illegibly (or as 0.5, a misprint) in the thesis — 0.0151 here, the SOHC-rocker value, as one
transcription uses; one transcription (from recall) gives the DOHC direct-acting row as 200 / 0.0076 /
0.5 / 10 (the other three: 133 / 0.0050 / 0.5 / 10.7); the attribution of the two auxiliary
polynomials (`AUXILIARIES`). The model was fitted to 1980s–1990s
spark-ignition engines; for a diesel it is an order-of-magnitude baseline, not a prediction. The
correlations are for 4-stroke engines. No published example evaluation could be found; the tests are
hand evaluations of the printed formulas.

**Chen & Flynn**, "Development of a single cylinder compression ignition research engine", SAE 650733
(1965): FMEP = A + B·p_max + C·c_m + D·c_m², the friction law 1-D engine codes read (for example GT-SUITE's
``EngFrictionCF``); `fit_chen_flynn` fits it by linear least squares and `chen_flynn_table` tabulates it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from .backend import finite
from .cycle import cycles_per_second
from .errors import DataError, SpecError
from .schema import Section, param
from .units import from_si, to_si

P_ATM = 101325.0  # Pa, standard atmosphere: p_a of the PNH gas-pressure term
FORMS = ("pnh", "sandoval")

#: μ₀ of Sandoval's √(μ/μ₀): ν₀ = 10.6 cSt, SAE 10W-30 at 90 °C (Sandoval 2002 §3.2, as transcribed), times
#: ρ ≈ 850 kg/m³ (assumption: mineral 10W-30 at 90 °C) [Pa·s]
MU_REF = 10.6e-6 * 850.0

_T1 = "[T18 Table 1] (DV6-type 1.6 l diesel)"
_T4 = "[T18 Table 4] rule as function of the bore B = 75 mm"


@dataclasses.dataclass(frozen=True)
class ValvetrainCoefficients:
    """Layout-dependent valve-train coefficients (FMEP kPa, lengths mm, speed rpm) and their source."""

    flat_follower: float            # C_ff [kPa·mm]
    roller_follower: float          # C_rf [kPa·mm/rpm]
    oscillating_hydrodynamic: float  # C_oh [kPa·mm^-0.5/rpm^0.5]
    oscillating_mixed: float        # C_om [kPa/mm·mm] (× L_v n_v/(S n_c))
    source: str


#: valve-train coefficients per layout (PNH 1989 / Sandoval 2002 Table 4.2, as transcribed)
VALVETRAIN = {
    "sohc_finger": ValvetrainCoefficients(600.0, 0.0227, 0.2, 42.8, "T4.2, 4/4"),
    "sohc_rocker": ValvetrainCoefficients(400.0, 0.0151, 0.5, 21.4, "T4.2, 4/4"),
    "sohc_direct": ValvetrainCoefficients(200.0, 0.0076, 0.5, 10.7, "T4.2, 2 transcriptions (the others "
                                          "have no SOHC direct-acting row)"),
    "dohc_finger": ValvetrainCoefficients(600.0, 0.0227, 0.2, 25.8, "T4.2, 2 transcriptions (row added by "
                                          "Sandoval; C_om ≈ 0.6 × SOHC finger)"),
    "dohc_direct": ValvetrainCoefficients(133.0, 0.0050, 0.5, 10.7, "T4.2, 3 of 4 (one, from recall: 200 / "
                                          "0.0076 / 0.5 / 10)"),
    "ohv": ValvetrainCoefficients(400.0, 0.0151, 0.5, 32.1, "T4.2 for C_ff, C_oh, C_om (3 of 4); C_rf illegible "
                                  "or misprinted 0.5 in the thesis, 0.0151 (SOHC rocker) as one transcription"),
}

#: auxiliaries a₀ [kPa], a₁ [kPa/rpm], a₂ [kPa/rpm²] (oil and water pumps, non-charging alternator).
#: "pnh": eq. 11 of Sandoval 2002, used in its App. A-2 total (3 transcriptions, 2 from the scan);
#: "refit": attributed to Sandoval & Heywood's refit by some transcriptions and to PNH as printed in
#: Heywood (1988) ch. 13 by one (from recall) — unresolved, hence a choice of its own (`pnh_fmep`)
AUXILIARIES = {
    "pnh": (6.23, 5.22e-3, -1.79e-7),
    "refit": (8.32, 1.86e-3, 7.45e-7),
}

#: N_b of the boundary-friction speed function 1 + N_b/N [rpm] (Sandoval 2002 eqs. 8.b, 10.b: 1000 → 500)
BOUNDARY_SPEED = {"pnh": 1000.0, "sandoval": 500.0}


@dataclasses.dataclass(frozen=True)
class PNHCoefficients:
    """Layout-independent term coefficients (FMEP kPa, lengths mm, speed rpm); PNH 1989 eqs. 7–10 as
    reproduced in Sandoval 2002 (all four transcriptions agree on each)."""

    seals: float = 1.22e5               # kPa·mm² : crankshaft seals
    bearings: float = 3.03e-4           # kPa/(rpm·mm²) : hydrodynamic journal bearings (main and rod)
    turbulent: float = 1.35e-10         # kPa/(rpm²·mm²) : turbulent dissipation in the main bearings
    skirt: float = 2.94e2               # kPa·mm·s/m : piston skirt, × U_p/B
    ring_tension: float = 4.06e4        # kPa·mm² : ring tension, × b(N)/B²
    gas_loading: float = 6.89           # kPa : ring gas-pressure loading
    gas_linear: float = 0.088           # - : × r_c
    gas_power: float = 0.182            # - : × r_c^(1.33 − K U_p)
    gas_exponent: float = 1.33          # -
    gas_speed: float = 2.38e-2          # s/m : K (Sandoval: 2K)
    cam_bearings: float = 244.0         # kPa·mm³/rpm : camshaft bearings
    cam_seals: float = 4.12             # kPa : camshaft seals (3 of 4 transcriptions; the fourth omits it)


PNH = PNHCoefficients()


@dataclasses.dataclass(frozen=True)
class BaselineEngine(Section):
    """The geometry numbers the PNH correlations need (defaults: the T18 reference engine)."""

    table = "baseline"
    bore: float = param("bore_mm", 75.0, gt=0, lt=1000, doc="cylinder bore B", source=_T1)
    stroke: float = param("stroke_mm", 88.0, gt=0, lt=2000, doc="stroke S", source=_T1)
    cylinders: int = param("cylinders", 4, ge=1, le=32, doc="number of cylinders n_c", source=_T1)
    compression_ratio: float = param("compression_ratio_1", 16.0, gt=1, lt=50, doc="compression ratio r_c",
                                     source=_T1)
    main_bearing_diameter: float = param("main_bearing_diameter_mm", 45.0, gt=0, doc="main bearing D_b",
                                         source=_T4 + ": 0.6·B")
    main_bearing_length: float = param("main_bearing_length_mm", 18.0, gt=0, doc="main bearing L_b",
                                       source=_T4 + ": 0.24·B")
    main_bearings: int = param("main_bearings", 5, ge=1, doc="number of main bearings n_b",
                               source="assumption: inline 4, one bearing either side of each crank throw")
    rod_bearing_diameter: float = param("rod_bearing_diameter_mm", 52.5, gt=0, doc="crank-pin bearing D",
                                        source=_T4 + ": 0.7·B")
    rod_bearing_length: float = param("rod_bearing_length_mm", 21.0, gt=0, doc="crank-pin bearing L",
                                      source=_T4 + ": 0.28·B")
    cam_bearings: int = param("cam_bearings", 10, ge=0, doc="number of camshaft bearings n_cb",
                              source="assumption: DOHC, 5 bearings per camshaft")
    valves: int = param("valves", 16, ge=0, doc="total number of valves n_v",
                        source="assumption: 4 valves per cylinder (T18: 8 or 16 unstated)")
    valve_lift: float = param("valve_lift_mm", 8.0, gt=0, lt=50, doc="maximum valve lift L_v",
                              source="assumption: typical passenger-car diesel valve lift 7-9 mm")
    follower: str = param("follower", "flat", choices=("flat", "roller"), doc="cam follower type",
                          source=_T1 + ": cam/tappet contact")
    layout: str = param("valvetrain_layout", "dohc_direct", choices=tuple(VALVETRAIN),
                        doc="valve-train layout, selects C_ff, C_rf, C_oh, C_om (`VALVETRAIN`)",
                        source="assumption: DOHC with bucket tappets (T18 Table 1: cam/tappet)")

    def __post_init__(self):
        for name, key in (("main_bearing_diameter", "main_bearing_diameter_mm"),
                          ("rod_bearing_diameter", "rod_bearing_diameter_mm")):
            if getattr(self, name) >= 1.5 * self.bore:
                raise SpecError(f"baseline.{key} = {getattr(self, name) * 1e3:g}: must be < 1.5·bore "
                                f"= {1.5 * self.bore * 1e3:g} mm")
        if self.main_bearings < 2 and self.cylinders > 1:
            raise SpecError(f"baseline.main_bearings = {self.main_bearings}: a {self.cylinders}-cylinder "
                            "crankshaft needs at least 2")

    @property
    def displacement(self) -> float:
        """Total swept volume V_d = π/4 B² S n_c [m³]."""
        return math.pi / 4 * self.bore**2 * self.stroke * self.cylinders


@dataclasses.dataclass(frozen=True)
class BaselineLosses:
    """PNH result per operating point: FMEP [Pa] and power [W] per component, and every term [Pa]."""

    fmep: dict[str, np.ndarray]
    power: dict[str, np.ndarray]
    terms: dict[str, np.ndarray]

    def to_frame(self) -> pd.DataFrame:
        """One row per point (grids flattened, C order): ``fmep_<component>_bar``, ``power_<component>_kW``."""
        cols = {f"fmep_{k}_bar": from_si(v, "bar") for k, v in self.fmep.items()}
        cols |= {f"power_{k}_kW": from_si(v, "kW") for k, v in self.power.items()}
        return pd.DataFrame({k: np.ravel(v) for k, v in cols.items()})


def mean_piston_speed(stroke: float, speed) -> np.ndarray:
    """c_m = 2 S n = S ω/π [m/s] for stroke [m] and crank speed ω [rad/s]."""
    return stroke * np.asarray(speed, dtype=float) / math.pi


def fmep_to_power(fmep, displacement: float, speed, strokes: int = 4) -> np.ndarray:
    """Power [W] of a mean effective pressure [Pa]: P = fmep·V_d·(ω/2π)·(2/strokes) (Heywood 1988 §2.7)."""
    return np.asarray(fmep, dtype=float) * displacement * cycles_per_second(np.asarray(speed, dtype=float), strokes)


def _positive(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise DataError(f"{name} must be finite and > 0; got {arr.ravel()[:5].tolist()}"
                        f"{' ...' if arr.size > 5 else ''}")
    return arr


def _bearing_term(c: PNHCoefficients, N, D: float, L: float, count: int, BSz: float):
    """Hydrodynamic journal-bearing term c·N D³ L n/(B² S n_c) [kPa] (PNH 1989; lengths in mm)."""
    return c.bearings * N * D**3 * L * count / BSz


def pnh_fmep(engine: BaselineEngine, speed, p_intake=P_ATM, viscosity=None, mu_ref: float = MU_REF,
             coefficients: PNHCoefficients = PNH, form: str = "sandoval",
             auxiliaries: str = "pnh") -> BaselineLosses:
    """Component FMEP [Pa] and power [W] of the PNH (``form="pnh"``) or Sandoval–Heywood correlations.

    ``speed`` crank speed ω [rad/s] (> 0), ``p_intake`` intake-manifold pressure [Pa] (boost for a
    turbocharged engine; it sets the ring gas loading), ``viscosity`` oil dynamic viscosity [Pa·s] of the
    √(μ/μ₀) scaling (Sandoval form only; None = μ₀), ``mu_ref`` μ₀ [Pa·s] (`MU_REF`), ``auxiliaries`` a key
    of `AUXILIARIES`. Arrays broadcast
    against each other (numpy, one value per operating point).
    """
    if form not in FORMS:
        raise SpecError(f"pnh_fmep: form = {form!r}: must be one of {FORMS}")
    if auxiliaries not in AUXILIARIES:
        raise SpecError(f"pnh_fmep: auxiliaries = {auxiliaries!r}: must be one of {tuple(AUXILIARIES)}")
    if form == "pnh" and viscosity is not None:
        raise DataError("pnh_fmep: form 'pnh' has no viscosity scaling; pass viscosity with form='sandoval'")
    c, vc = coefficients, VALVETRAIN[engine.layout]
    omega = _positive("speed [rad/s]", speed)
    p_in = _positive("p_intake [Pa]", p_intake)
    scale = np.ones(()) if viscosity is None else np.sqrt(_positive("viscosity [Pa s]", viscosity)
                                                          / _positive("mu_ref [Pa s]", mu_ref))
    omega, p_in, scale = np.broadcast_arrays(omega, p_in, scale)
    N = from_si(omega, "rpm")
    mm = lambda length: from_si(length, "mm")  # noqa: E731
    B, S, z = mm(engine.bore), mm(engine.stroke), engine.cylinders
    BSz = B**2 * S * z
    Up = mean_piston_speed(engine.stroke, omega)
    Db, Lb = mm(engine.main_bearing_diameter), mm(engine.main_bearing_length)
    Lv, nv = mm(engine.valve_lift), engine.valves
    boundary = 1.0 + BOUNDARY_SPEED[form] / N
    rc = engine.compression_ratio
    sandoval = form == "sandoval"
    K = (2.0 if sandoval else 1.0) * c.gas_speed
    if engine.follower == "flat":
        follower = vc.flat_follower * boundary * nv / (S * z)
    else:
        follower = vc.roller_follower * N * nv / (S * z)
    a0, a1, a2 = AUXILIARIES[auxiliaries]
    kpa = {
        "crankshaft_seals": np.full_like(N, c.seals * Db / BSz),
        "main_bearings": scale * _bearing_term(c, N, Db, Lb, engine.main_bearings, BSz),
        "main_bearing_turbulence": c.turbulent * Db**2 * N**2 * engine.main_bearings / z,
        "piston_skirt": scale * c.skirt * Up / B,
        "ring_tension": c.ring_tension * boundary / B**2,
        "rod_bearings": scale * _bearing_term(c, N, mm(engine.rod_bearing_diameter),
                                              mm(engine.rod_bearing_length), z, BSz),
        "ring_gas_loading": c.gas_loading * p_in / P_ATM
        * ((scale if sandoval else 1.0) * c.gas_linear * rc + c.gas_power * rc ** (c.gas_exponent - K * Up)),
        "cam_bearings": scale * c.cam_bearings * N * engine.cam_bearings / BSz,
        "cam_seals": np.full_like(N, c.cam_seals),
        "follower": follower,
        "valve_oscillating_hydrodynamic": scale * vc.oscillating_hydrodynamic * Lv**1.5 * np.sqrt(N) * nv
        / (B * S * z),
        "valve_oscillating_mixed": vc.oscillating_mixed * boundary * Lv * nv / (S * z),
        "auxiliaries": a0 + a1 * N + a2 * N**2,
    }
    terms = {k: finite(to_si(v, "kPa"), f"PNH term {k}") for k, v in kpa.items()}
    groups = {
        "crankshaft": ("crankshaft_seals", "main_bearings", "main_bearing_turbulence"),
        "reciprocating": ("piston_skirt", "ring_tension", "rod_bearings", "ring_gas_loading"),
        "valvetrain": ("cam_bearings", "cam_seals", "follower", "valve_oscillating_hydrodynamic",
                       "valve_oscillating_mixed"),
        "auxiliaries": ("auxiliaries",),
    }
    fmep = {g: sum(terms[t] for t in members) for g, members in groups.items()}
    fmep["total"] = sum(fmep[g] for g in groups)
    power = {k: fmep_to_power(v, engine.displacement, omega) for k, v in fmep.items()}
    return BaselineLosses(fmep=fmep, power=power, terms=terms)


@dataclasses.dataclass(frozen=True)
class ChenFlynn:
    """FMEP = a + b·p_max + c·c_m + d·c_m² (SI: a [Pa], b [-], c [Pa·s/m], d [Pa·s²/m²]) and its fit."""

    a: float
    b: float
    c: float
    d: float
    r_squared: float = 1.0
    rmse: float = 0.0  # Pa

    def fmep(self, p_max, c_m) -> np.ndarray:
        """FMEP [Pa] at peak cylinder pressure p_max [Pa] and mean piston speed c_m [m/s]."""
        p, v = np.asarray(p_max, dtype=float), np.asarray(c_m, dtype=float)
        return self.a + self.b * p + self.c * v + self.d * v**2


def fit_chen_flynn(fmep, p_max, c_m) -> ChenFlynn:
    """Linear least-squares fit of the Chen–Flynn law to points (fmep [Pa], p_max [Pa], c_m [m/s]).

    Needs at least 4 points with p_max varying independently of c_m and at least 3 distinct c_m;
    otherwise the coefficients are not determined and `DataError` says so.
    """
    y, p, v = (np.asarray(x, dtype=float).ravel() for x in (fmep, p_max, c_m))
    if not (y.size == p.size == v.size):
        raise DataError(f"fit_chen_flynn: fmep, p_max, c_m have {y.size}, {p.size}, {v.size} values; "
                        "they must have one value per point each")
    for name, arr in (("fmep", y), ("p_max", p), ("c_m", v)):
        if not np.all(np.isfinite(arr)):
            raise DataError(f"fit_chen_flynn: {name} has non-finite values")
    if y.size < 4:
        raise DataError(f"fit_chen_flynn: {y.size} point(s); the 4 coefficients need at least 4")
    X = np.column_stack([np.ones_like(p), p, v, v**2])
    norms = np.max(np.abs(X), axis=0)
    norms[norms == 0] = 1.0
    Xs = X / norms  # column scaling: p_max ~1e7 Pa against c_m ~10 m/s
    if np.linalg.matrix_rank(Xs) < 4:
        raise DataError("fit_chen_flynn: the points do not determine A, B, C, D; vary p_max independently "
                        "of c_m and use at least 3 distinct piston speeds")
    coef_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    coef = coef_s / norms
    resid = y - X @ coef
    ss_res, ss_tot = float(resid @ resid), float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return ChenFlynn(*map(float, coef), r_squared=r2, rmse=math.sqrt(ss_res / y.size))


def chen_flynn_table(coeffs: ChenFlynn, speeds_rpm, p_max_bar, stroke: float) -> pd.DataFrame:
    """Chen–Flynn FMEP on a grid of speeds [rpm] × peak pressures [bar] for a stroke [m].

    Long format, speed-major, columns ``speed_rpm``, ``p_max_bar``, ``mean_piston_speed_m_per_s``,
    ``fmep_bar``; the coefficients are in ``attrs`` in the units 1-D codes use (bar, bar/bar,
    bar·s/m, bar·s²/m²).
    """
    n = np.atleast_1d(np.asarray(speeds_rpm, dtype=float))
    p = np.atleast_1d(np.asarray(p_max_bar, dtype=float))
    _positive("speeds_rpm", n)
    _positive("p_max_bar", p)
    _positive("stroke [m]", stroke)
    nn, pp = np.meshgrid(n, p, indexing="ij")
    cm = mean_piston_speed(stroke, to_si(nn.ravel(), "rpm"))
    fmep = finite(coeffs.fmep(to_si(pp.ravel(), "bar"), cm), "Chen-Flynn FMEP")
    table = pd.DataFrame({"speed_rpm": nn.ravel(), "p_max_bar": pp.ravel(),
                          "mean_piston_speed_m_per_s": cm, "fmep_bar": from_si(fmep, "bar")})
    table.attrs.update({"A_bar": coeffs.a / 1e5, "B_1": coeffs.b, "C_bar_s_per_m": coeffs.c / 1e5,
                        "D_bar_s2_per_m2": coeffs.d / 1e5, "r_squared": coeffs.r_squared})
    return table
