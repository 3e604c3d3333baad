"""Valve-train friction: cam–flat tappet and cam–roller follower contacts [T18 §4.3, App. A].

Pipeline per cam kind (intake, exhaust), all over the crank-angle grid without Python loops over angles:

1. lift law h(β) of the cam angle β = cam_ratio·α (default: Dudley polydyne; option: a user table,
   resampled by a least-squares Fourier series) → h, dh/dβ, d²h/dβ² (numbers, not symbols);
2. follower kinematics per unit cam speed — flat tappet [T18 Eqs A.1–A.9], roller [T18 Eqs A.10–A.23,
   corrected, see `roller_geometry`] — and the equivalent contact radius;
3. normal force [T18 Eqs A.24–A.26] with the inertia sign of docs/errata.md #4 (+), gas load A_v(p − p_port)
   while open, an optional base-circle preload while closed, clamped smoothly at 0; the friction is
   multiplied by a contact gate that is exactly 0 where the physical load is ≤ 0 (`cam_load`);
4. EHL film, Greenwood–Tripp asperity contact, film shear / rolling traction (`tribology`);
5. friction power per contact and the cycle-averaged total [T18 Eq. 47] (docs/errata.md #1).

Cylinder k's valves see that cylinder's pressure p_cyl[:, k] (traces over engine crank angle, cylinder k
firing at firing_angles[k]); each trace is shifted into its cylinder's own frame so that one lift trace
serves all cylinders. The model is written for a 4-stroke (valve timing relative to gas-exchange TDC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .. import backend, tribology
from ..acausal import Component, Flange
from ..cycle import CycleGrid
from ..errors import DataError, ModelError, SpecError
from ..schema import Section, param
from ..smooth import WIDTHS, smooth_positive, smooth_step
from ..units import from_si, split_unit
from . import valve_drive

FOLLOWERS = ("flat_tappet", "roller")
KINDS = ("intake", "exhaust")

_SRC_DV6 = ("assumption: PSA/Ford DV6 1.6 HDi 16V is DOHC with 4 valves per cylinder "
            "(2 intake + 2 exhaust), each valve on its own cam lobe; T18 is silent")


@dataclass(frozen=True)
class ValveTrain(Section):
    """Valve-train geometry, masses, spring, materials and model options (TOML table ``[valvetrain]``)."""

    table = "valvetrain"

    follower: str = param("follower", "flat_tappet", choices=FOLLOWERS,
                          doc="cam follower type", source="T18 Table 1 (cam/tappet contact)")
    layout: str = param("layout", "direct", choices=valve_drive.LAYOUTS,
                        doc="valve drive: direct acting (bucket on the valve), finger follower (end pivot, "
                            "cam between pivot and valve), rocker arm (centre pivot, overhead cam), "
                            "ohv_pushrod (cam in block: lifter, pushrod, rocker)",
                        source="T18 Table 1 (direct-acting cam/tappet)")
    camshafts_per_bank: int = param("camshafts_per_bank", 2, ge=1, le=2,
                                    doc="overhead camshafts per bank, 1 (SOHC) or 2 (DOHC); selects the "
                                        "PNH baseline coefficients (1 for ohv_pushrod)", source=_SRC_DV6)
    n_intake_valves: int = param("n_intake_valves", 8, ge=1, plausible=(1, 64),
                                 doc="N_IV, intake valves of the engine [T18 Eq. 47]",
                                 source=_SRC_DV6)
    n_exhaust_valves: int = param("n_exhaust_valves", 8, ge=1, plausible=(1, 64),
                                  doc="N_EV, exhaust valves of the engine",
                                  source=_SRC_DV6)
    # --- cam lobes ---------------------------------------------------------------------------------
    base_radius: float = param("base_radius_mm", 19.0, gt=0, plausible=(8.0, 150.0), doc="cam base-circle radius R_0",
                               source="assumption: typical direct-acting bucket cam of a 75 mm-bore 4V engine")
    intake_max_lift: float = param("intake_max_lift_mm", 8.0, gt=0, plausible=(2.0, 60.0),
                                   doc="maximum intake valve lift",
                                   source="assumption: typical 4V passenger-car diesel (≈ 0.3 × valve diameter)")
    exhaust_max_lift: float = param("exhaust_max_lift_mm", 8.0, gt=0, plausible=(2.0, 60.0),
                                    doc="maximum exhaust valve lift",
                                    source="assumption: as intake")
    intake_open: float = param("intake_open_btdc_deg", 20.0, gt=-90, lt=90,
                               doc="intake opening (zero lift), crank deg before gas-exchange TDC",
                               source="assumption: zero-lift timing of a polydyne with ≈ 185° at 1 mm lift")
    intake_close: float = param("intake_close_abdc_deg", 40.0, gt=-90, lt=180,
                                doc="intake closing (zero lift), crank deg after BDC", source="assumption")
    exhaust_open: float = param("exhaust_open_bbdc_deg", 50.0, gt=-90, lt=180,
                                doc="exhaust opening (zero lift), crank deg before BDC", source="assumption")
    exhaust_close: float = param("exhaust_close_atdc_deg", 10.0, gt=-90, lt=90,
                                 doc="exhaust closing (zero lift), crank deg after gas-exchange TDC",
                                 source="assumption")
    polydyne_order: int = param("polydyne_order", 10, ge=4, le=30,
                                option=True, doc="N of the 2-N-(2N-2)-(3N-4)-(4N-6) polydyne lift law",
                                source="Dudley, SAE Quart. Trans. 2 (1948) 19; Norton, Cam Design and "
                                       "Manufacturing Handbook (2009) ch. 5")
    intake_table_angle: tuple[float, ...] | None = param(
        "intake_lift_table_cam_deg", None, plausible=(-360.0, 720.0),
        doc="optional intake lift table: cam angle (0 = firing TDC of the cylinder, one revolution)",
        source="user data")
    intake_table_lift: tuple[float, ...] | None = param("intake_lift_table_mm", None,
                                                        plausible=(0.0, 60.0),
                                                        doc="optional intake lift table: lift", source="user data")
    exhaust_table_angle: tuple[float, ...] | None = param("exhaust_lift_table_cam_deg", None, plausible=(-360.0, 720.0),
                                                          doc="optional exhaust lift table: cam angle",
                                                          source="user data")
    exhaust_table_lift: tuple[float, ...] | None = param("exhaust_lift_table_mm", None,
                                                         plausible=(0.0, 60.0),
                                                         doc="optional exhaust lift table: lift", source="user data")
    table_harmonics: int = param("lift_table_harmonics", 40, ge=4, le=400,
                                 option=True,
                                 doc="harmonics of the Fourier series fitted to a lift table", source="assumption")
    table_tolerance: float = param("lift_table_tolerance_pct", 1.0, gt=0, le=20,
                                   option=True,
                                   doc="allowed rms residual of the Fourier fit and end mismatch, % of max lift",
                                   source="assumption")
    open_lift: float = param("open_lift_mm", 0.05, gt=0, lt=2,
                             option=True, doc="lift above which the valve counts as open (load on the cam)",
                             source="assumption: of the order of a lash/ramp height")
    # --- follower -----------------------------------------------------------------------------------
    tappet_diameter: float = param("tappet_diameter_mm", 31.0, gt=0,
                                   plausible=(15.0, 150.0),
                                   doc="flat-tappet (bucket) face diameter", source="assumption")
    roller_radius: float = param("roller_radius_mm", 9.0, gt=0, plausible=(3.0, 80.0), doc="roller radius R_f",
                                 source="assumption: typical passenger-car roller follower")
    roller_mass: float = param("roller_mass_g", 10.0, gt=0,
                               plausible=(1.0, 5000.0),
                               doc="roller mass; inertia ½ m R_f² (solid disc)", source="assumption")
    offset: float = param("follower_offset_mm", 0.0, plausible=(-30.0, 30.0),
                          doc="offset e of the follower axis from the cam centre",
                          source="assumption (in-line follower)")
    cam_width: float = param("cam_width_mm", 15.0, gt=0, plausible=(5.0, 150.0), doc="contact length L_cam",
                             source="assumption")
    roller_pin_bearing: str = param("roller_pin_bearing", "needle", choices=tuple(valve_drive.PIN_FRICTION),
                                    doc="bearing of the roller on its pin (friction at the pin speed)",
                                    source=valve_drive.PIN_FRICTION_SOURCE)
    roller_pin_friction: float | None = param("roller_pin_friction_1", None, ge=0, le=0.2,
                                              doc="μ_pin of the roller-pin bearing; empty: the bearing type's",
                                              source=valve_drive.PIN_FRICTION_SOURCE)
    roller_pin_radius: float = param("roller_pin_radius_mm", 4.0, gt=0, plausible=(1.5, 30.0),
                                     doc="roller-pin (bearing bore) radius r_pin",
                                     source="assumption: 8 mm pin in a 9 mm-radius roller")
    roller_slip: bool = param("roller_slip", False, option=True,
                              doc="roller speed from its own dynamics (I_f dω_f/dt = R_f F − T_pin, traction "
                                  "|F| ≤ τ₀A + κF_N): slip and its loss where traction cannot keep it rolling; "
                                  "false: rolls without slip (T18)", source="this module (`valve_drive.roller_slip`)")
    tappet_rotation: float = param("tappet_rotation_1", 0.0, ge=0, lt=1, plausible=(0.0, 0.5),
                                   doc="rotating bucket: tappet surface speed at the contact as a fraction f "
                                       "of the cam's sliding speed (sliding (1 − f)·v_s); 0 = T18",
                                   source="assumption (T18: non-rotating tappet, sliding ω_c(R_0 + h))")
    tappet_lobe_offset: float | None = param(
        "tappet_lobe_offset_mm", None, ge=0, lt=50, plausible=(0.0, 10.0),
        doc="rotating bucket (flat tappet; a roller has none): offset e of the tappet axis from the cam lobe's "
            "mid-plane (along the camshaft); "
            "sets the rotation of a free-running bucket (surface fraction e/√(e² + L_cam²/4)) instead of "
            "tappet_rotation_1", source="valve_drive.bucket_rotation (moment balance of the cam "
                                        "friction; Willermet et al., J. Tribol. 112 (1990) 655)")
    # --- lever (finger follower, rocker arm, OHV rocker) -------------------------------------------------
    rocker_ratio: float = param("rocker_ratio_1", 1.0, gt=0.5, lt=3.0, plausible=(1.0, 2.2),
                                doc="kinematic ratio r = valve lift / cam-follower lift = L_v/L_c (1: direct)",
                                source="assumption: 1 for direct acting; levers typically 1.3–1.8")
    rocker_cam_arm: float = param("rocker_cam_arm_mm", 30.0, gt=0, lt=200, plausible=(10.0, 80.0),
                                  doc="arm L_c from the pivot to the cam (or pushrod) contact", source="assumption")
    rocker_inertia: float = param("rocker_inertia_g_cm2", 0.0, ge=0, lt=1e5, plausible=(0.0, 5000.0),
                                  doc="moment of inertia I_r of the arm about its pivot",
                                  source="assumption (0: no arm)")
    pushrod_mass: float = param("pushrod_mass_g", 0.0, ge=0, lt=2000, plausible=(0.0, 500.0),
                                doc="pushrod mass (ohv_pushrod; moves with the lifter)", source="assumption")
    pivot_radius: float = param("pivot_radius_mm", 8.0, gt=0, lt=50, plausible=(2.0, 25.0),
                                doc="friction radius r_p of the rocker shaft / pivot ball", source="assumption")
    pivot_friction: float = param("pivot_friction_1", 0.05, ge=0, le=0.5, plausible=(0.005, 0.2),
                                  doc="Coulomb coefficient μ_p of the oscillating pivot",
                                  source="assumption: boundary/mixed lubrication of an oscillating pin, "
                                         "between a hydrodynamic bush (0.01–0.02) and dry steel")
    # --- dynamics -----------------------------------------------------------------------------------
    base_circle_preload: float = param("base_circle_preload_N", 0.0, ge=0, lt=1000, plausible=(0.0, 200.0),
                                       doc="follower load on the base circle (hydraulic lash adjuster: "
                                           "plunger spring + oil pressure × plunger area); 0 = no load",
                                       source="T18 App. A.3 (F_N = 0 while closed, default); an HLA is "
                                              "of the order of 10–50 N (assumption)")
    spring_preload: float = param("spring_preload_N", 180.0, ge=0, plausible=(20.0, 20000.0),
                                  doc="spring preload F_k,0 [T18 Eq. A.25]",
                                  source="assumption: default cam separates above ≈ 8100 rpm")
    spring_rate: float = param("spring_rate_N_per_mm", 30.0, ge=0, plausible=(5.0, 2000.0),
                               doc="spring rate k_s [T18 Eq. A.25]",
                               source="assumption")
    valve_mass: float = param("valve_mass_g", 45.0, gt=0, plausible=(10.0, 20000.0),
                              doc="valve mass m_v [T18 Eq. A.24]",
                              source="assumption: 26 mm head steel valve")
    spring_mass: float = param("spring_mass_g", 35.0, ge=0, plausible=(0.0, 10000.0),
                               doc="spring mass m_s (a_s = a_v/2) [T18 Eq. A.24]",
                               source="assumption")
    follower_mass: float = param("follower_mass_g", 35.0, ge=0,
                                 plausible=(0.0, 10000.0),
                                 doc="tappet / follower mass moving with the valve (not in T18; 0 = paper)",
                                 source="assumption: bucket tappet with shim")
    intake_valve_diameter: float = param("intake_valve_diameter_mm", 26.0, gt=0,
                                         plausible=(10.0, 200.0), doc="intake valve head diameter (gas load area A_v)",
                                         source="assumption: ≈ 0.35 × bore for 4V")
    exhaust_valve_diameter: float = param("exhaust_valve_diameter_mm", 23.0, gt=0,
                                          plausible=(10.0, 200.0),
                                          doc="exhaust valve head diameter", source="assumption: ≈ 0.3 × bore")
    intake_port_pressure: float = param("intake_port_pressure_bar", 1.0, gt=0,
                                        plausible=(0.3, 6.0),
                                        doc="intake port pressure when not passed in", source="assumption")
    exhaust_port_pressure: float = param("exhaust_port_pressure_bar", 1.1, gt=0,
                                         plausible=(0.3, 8.0),
                                         doc="exhaust port pressure when not passed in", source="assumption")
    # --- materials and surfaces -------------------------------------------------------------------
    cam_modulus: float = param("cam_modulus_GPa", 170.0, gt=0, plausible=(70.0, 450.0), doc="cam Young's modulus",
                               source="assumption: chilled cast iron; gives E_c = 205 GPa, in T18 Table 5 range")
    cam_poisson: float = param("cam_poisson_1", 0.28, ge=0, lt=0.5, plausible=(0.2, 0.35),
                               doc="cam Poisson ratio", source="assumption")
    follower_modulus: float = param("follower_modulus_GPa", 210.0, gt=0, plausible=(70.0, 450.0),
                                    doc="follower Young's modulus",
                                    source="steel")
    follower_poisson: float = param("follower_poisson_1", 0.3, ge=0, lt=0.5, plausible=(0.2, 0.35),
                                    doc="follower Poisson ratio",
                                    source="steel")
    cam_roughness: float = param("cam_roughness_um", 0.283, gt=0, plausible=(0.01, 3.0), doc="cam rms roughness",
                                 source="T18 Table 5 composite σ = 0.4 µm split equally")
    follower_roughness: float = param("follower_roughness_um", 0.283, gt=0, plausible=(0.01, 3.0),
                                      doc="follower rms roughness",
                                      source="T18 Table 5 composite σ = 0.4 µm split equally")
    rho_zeta_sigma: float = param("rho_zeta_sigma_1", 0.055, gt=0, plausible=(0.01, 0.2), option=True,
                                  doc="roughness parameter ρζσ",
                                  source="T18 Table 5")
    sigma_over_zeta: float = param("sigma_over_zeta_1", 0.001, gt=0, plausible=(1e-4, 0.1), option=True,
                                   doc="σ/ζ", source="T18 Table 5")
    eyring_stress: float = param("eyring_stress_MPa", 2.0, gt=0, plausible=(0.5, 20.0), option=True,
                                 doc="Eyring stress τ_0 [T18 Eqs 30, 40]",
                                 source="T18 Table 5 (2–10 MPa), lower end")
    boundary_coefficient: float = param("boundary_coefficient_1", 0.17, ge=0, plausible=(0.02, 0.4), option=True,
                                        doc="k_m [T18 Eq. 30]",
                                        source="T18 Table 5")
    limiting_shear_slope: float = param("limiting_shear_slope_1", 0.08, ge=0, plausible=(0.01, 0.3), option=True,
                                        doc="κ [T18 Eq. 40]",
                                        source="T18 Table 5")
    entrainment_floor: float = param("entrainment_floor_m_per_s", 0.05, gt=0,
                                     option=True, doc="v_e floor √(v_e² + v₀²): film guard where v_e changes sign "
                                         "(docs/errata.md #17)", source="assumption: squeeze-film retention")
    # --- options --------------------------------------------------------------------------------------
    asperity_modulus: str = param("asperity_modulus", "E_star", choices=("E_star", "E_prime"),
                                  option=True,
                                  doc="modulus in [T18 Eq. 32]: Greenwood–Tripp E* = E_c/2, or E_c as printed",
                                  source="Greenwood & Tripp, Proc. IMechE 185 (1970) 625; docs/errata.md #20")
    asperity_functions: str = param("asperity_functions", "exact", choices=("exact", "fit"),
                                    option=True, doc="F_2, F_5/2 exact or the fits of [T18 Eqs 36–37] (cut off)",
                                    source="docs/errata.md #5")
    shear_model: str = param("shear_model", "limiting", choices=tribology.SHEAR_MODELS,
                             option=True,
                             doc="film shear: smooth limiting shear, or the paper's switch [T18 Eqs 39–40]",
                             source="docs/errata.md #18")
    power_speed: str = param("power_speed", "sliding", choices=("sliding", "contact"),
                             option=True, doc="speed multiplying the friction force in [T18 Eq. 47]: the dissipating "
                                 "(sliding / entrainment) speed, or the contact speed v_c as printed",
                             source="docs/errata.md #16")
    roller_kinematics: str = param("roller_kinematics", "corrected", choices=("corrected", "literal"),
                                   option=True,
                                   doc="roller speeds: corrected (v_c = ω_c·ab′, v_e from the contact-point "
                                       "motion) or [T18 Eqs A.11, A.18, A.23] as printed", source="this module")

    def __post_init__(self):
        _check_bounds(self)
        self._check_tables()
        object.__setattr__(self, "_laws", {kind: _lift_law(self, kind) for kind in KINDS})  # cache, not a field
        if self.follower == "roller" and abs(self.offset) >= self.base_radius + self.roller_radius:
            raise SpecError(f"valvetrain.follower_offset_mm = {self.offset * 1e3:g}: |e| must be < R_0 + R_f = "
                            f"{(self.base_radius + self.roller_radius) * 1e3:g} mm")
        self._check_layout()
        self._check_bucket()
        for kind in KINDS:
            _check_geometry(self, kind)

    def _check_bucket(self) -> None:
        e = self.tappet_lobe_offset
        if e is None:
            return
        if self.tappet_rotation > 0:
            raise SpecError("valvetrain: give tappet_lobe_offset_mm (rotation from the offset) or "
                            "tappet_rotation_1 (a fraction), not both")
        if e + 0.5 * self.cam_width > 0.5 * self.tappet_diameter:
            raise SpecError(f"valvetrain.tappet_lobe_offset_mm = {e * 1e3:g}: the lobe (cam_width_mm = "
                            f"{self.cam_width * 1e3:g}) must stay on the tappet face: e + L/2 <= D/2 = "
                            f"{self.tappet_diameter * 500:g} mm")

    @property
    def bucket_rotation(self) -> tuple[float, float]:
        """Rotating bucket (f, s): tappet surface speed and sliding speed per unit cam sliding speed, from
        `tappet_rotation_1` (f, 1 − f) or from the lobe offset (`valve_drive.bucket_rotation`); (0, 1) for a
        roller and a non-rotating tappet (T18)."""
        if self.follower != "flat_tappet":
            return 0.0, 1.0
        if self.tappet_lobe_offset is None:
            return self.tappet_rotation, 1.0 - self.tappet_rotation
        return valve_drive.bucket_rotation(self.tappet_lobe_offset, self.cam_width)

    def _check_layout(self) -> None:
        if self.layout == "direct":
            extra = {"rocker_ratio_1": self.rocker_ratio != 1.0, "rocker_inertia_g_cm2": self.rocker_inertia > 0,
                     "pushrod_mass_g": self.pushrod_mass > 0}
            bad = [k for k, v in extra.items() if v]
            if bad:
                raise SpecError(f"valvetrain.{bad[0]} is set but valvetrain.layout = 'direct' has no lever; "
                                "choose finger_follower, rocker_arm or ohv_pushrod")
        if self.layout == "finger_follower" and self.rocker_ratio <= 1.0:
            raise SpecError(f"valvetrain.rocker_ratio_1 = {self.rocker_ratio:g}: a finger follower (cam between "
                            "pivot and valve) has r = L_v/L_c > 1")
        if self.pushrod_mass > 0 and self.layout != "ohv_pushrod":
            raise SpecError(f"valvetrain.pushrod_mass_g is set but valvetrain.layout = {self.layout!r}; "
                            "only ohv_pushrod has a pushrod")
        if self.layout == "ohv_pushrod" and self.camshafts_per_bank != 1:
            raise SpecError("valvetrain.camshafts_per_bank must be 1 for layout = 'ohv_pushrod' (cam in block)")

    def _check_tables(self) -> None:
        for kind in KINDS:
            a, h = getattr(self, f"{kind}_table_angle"), getattr(self, f"{kind}_table_lift")
            if (a is None) != (h is None):
                raise SpecError(f"valvetrain.{kind}_lift_table_cam_deg and {kind}_lift_table_mm must be given "
                                "together")
            if a is not None and len(a) != len(h):
                raise SpecError(f"valvetrain.{kind}_lift_table_mm has {len(h)} values but "
                                f"{kind}_lift_table_cam_deg has {len(a)}")

    @property
    def effective_modulus(self) -> float:
        """E_c = E′ [Pa] [T18 Eq. 28]."""
        return tribology.effective_modulus(self.cam_modulus, self.cam_poisson,
                                           self.follower_modulus, self.follower_poisson)

    @property
    def roughness(self) -> float:
        """Composite rms roughness σ [m]."""
        sigma = tribology.composite_roughness(self.cam_roughness, self.follower_roughness)
        return sigma if backend.is_symbolic(sigma) else float(sigma)

    @property
    def moving_mass(self) -> float:
        """Equivalent mass on the valve acceleration [kg] [T18 Eq. A.24] (a_s = a_v/2), lever reduced
        (`valve_drive.valve_side_mass`)."""
        return valve_drive.valve_side_mass(self.valve_mass, self.spring_mass, self.follower_mass, self.pushrod_mass,
                                           self.rocker_inertia, self.rocker_cam_arm, self.rocker_ratio, self.layout)

    @property
    def pin_friction(self) -> float:
        """μ_pin of the roller-pin bearing [-] (the key, or the bearing type's)."""
        if self.roller_pin_friction is not None:
            return self.roller_pin_friction
        return valve_drive.PIN_FRICTION[self.roller_pin_bearing]

    def lift_law(self, kind: str) -> PolydyneLift | FourierLift:
        """The lift law h(β) of the ``kind`` ("intake" | "exhaust") cam of cylinder 1 (built once)."""
        if kind not in KINDS:
            raise SpecError(f"cam kind {kind!r}: must be one of {KINDS}")
        return self._laws[kind]


def _check_bounds(section: Section) -> None:
    """Re-check the declared bounds on the SI values (direct construction / `replace` bypass `from_table`)."""
    tests = {">": ("gt", float.__gt__), ">=": ("ge", float.__ge__), "<": ("lt", float.__lt__),
             "<=": ("le", float.__le__)}
    for f in section.fields():
        meta, value = f.metadata, getattr(section, f.name)
        if not isinstance(value, int | float) or isinstance(value, bool):
            continue
        try:
            unit = split_unit(meta["key"])[1]
        except SpecError:
            unit = "1"
        shown = float(from_si(value, unit))
        path = f"{section.table}.{meta['key']}"
        if not math.isfinite(shown):
            raise SpecError(f"{path} = {shown!r}: must be a finite number")
        for sym, (op, test) in tests.items():
            if meta[op] is not None and not test(shown, float(meta[op])):
                raise SpecError(f"{path} = {shown:g}: must be {sym} {meta[op]:g}")


# ----------------------------------------------------------------------------------------------------
# Lift laws h(β): callables returning (h, dh/dβ, d²h/dβ²) in m, m/rad, m/rad² for cam angles β [rad]
# ----------------------------------------------------------------------------------------------------


@lru_cache(maxsize=32)
def polydyne_coefficients(order: int) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """Powers (2, N, 2N−2, 3N−4, 4N−6) and coefficients C of y(x) = 1 + Σ C_p x^p, |x| ≤ 1.

    Conditions y(±1) = y′ = y″ = y‴ = y⁗ = 0 (Dudley 1948 polydyne family): C⁴ at the ends (jerk and
    its derivative continuous), C∞ inside, nose acceleration y″(0) = 2C₂.
    """
    powers = (2, order, 2 * order - 2, 3 * order - 4, 4 * order - 6)
    mat = np.array([[math.perm(p, d) for p in powers] for d in range(5)], dtype=float)
    rhs = np.array([-1.0, 0.0, 0.0, 0.0, 0.0])
    return powers, tuple(np.linalg.solve(mat, rhs))


def _wrap(angle):
    """Angle wrapped to [−π, π)."""
    return np.mod(np.asarray(angle, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PolydyneLift:
    """Symmetric polydyne lift event: ``max_lift`` [m], centred at cam angle ``center`` [rad], lasting
    ``2·half_width`` [rad of cam] (zero lift to zero lift)."""

    max_lift: float
    center: float
    half_width: float
    order: int = 10

    def __call__(self, beta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        powers, coeffs = polydyne_coefficients(self.order)
        x = _wrap(np.asarray(beta, dtype=float) - self.center) / self.half_width
        inside = np.abs(x) < 1.0
        xi = np.where(inside, x, 0.0)
        y = 1.0 + sum(c * xi**p for p, c in zip(powers, coeffs, strict=True))
        y1 = sum(c * p * xi ** (p - 1) for p, c in zip(powers, coeffs, strict=True))
        y2 = sum(c * p * (p - 1) * xi ** (p - 2) for p, c in zip(powers, coeffs, strict=True))
        scale = np.where(inside, self.max_lift, 0.0)
        return scale * y, scale * y1 / self.half_width, scale * y2 / self.half_width**2


@dataclass(frozen=True)
class FourierLift:
    """Periodic lift h(β) = a₀ + Σ_k a_k cos kβ + b_k sin kβ (least-squares fit of a table)."""

    a0: float
    a: tuple[float, ...]
    b: tuple[float, ...]

    @classmethod
    def fit(cls, angle, lift, harmonics: int = 40, tolerance: float = 0.01,
            name: str = "lift table") -> FourierLift:
        """Fit a lift table (cam angle [rad] over one revolution, lift [m]); SpecError naming ``name``.

        Periodicity test: angles strictly increasing over at most 2π; a table that closes the revolution
        (last = first + 2π) must end at the lift it starts with (within ``tolerance``·max lift), one that
        does not must leave a wrap-around gap ≤ 1.5 × its largest step. Smoothability test (C²): the
        ``harmonics``-term series (C∞) must reproduce the table to an rms residual ≤ ``tolerance``·max lift.
        """
        ang, h = np.asarray(angle, dtype=float), np.asarray(lift, dtype=float)
        if ang.ndim != 1 or ang.shape != h.shape or not (np.all(np.isfinite(ang)) and np.all(np.isfinite(h))):
            raise SpecError(f"{name}: angle and lift must be finite 1-D arrays of equal length")
        steps = np.diff(ang)
        if np.any(steps <= 0):
            raise SpecError(f"{name}: cam angles must be strictly increasing")
        hmax = float(np.max(np.abs(h)))
        if hmax <= 0 or np.min(h) < -tolerance * hmax:
            raise SpecError(f"{name}: lift must be ≥ 0 with a positive maximum")
        span = ang[-1] - ang[0]
        if span > 2.0 * math.pi + 1e-9:
            raise SpecError(f"{name}: covers {math.degrees(span):.6g} cam deg; one revolution is 360")
        if abs(span - 2.0 * math.pi) <= 1e-9:
            if abs(h[-1] - h[0]) > tolerance * hmax:
                raise SpecError(f"{name}: not periodic: lift {h[0] * 1e3:g} mm at the start, "
                                f"{h[-1] * 1e3:g} mm one revolution later")
            ang, h = ang[:-1], h[:-1]
        elif 2.0 * math.pi - span > 1.5 * float(np.max(steps)):
            raise SpecError(f"{name}: covers only {math.degrees(span):.6g} of 360 cam deg")
        if ang.size < 2 * harmonics + 1:
            raise SpecError(f"{name}: {ang.size} points cannot determine {harmonics} harmonics "
                            f"(need ≥ {2 * harmonics + 1})")
        k = np.arange(1, harmonics + 1)
        basis = np.hstack([np.ones((ang.size, 1)), np.cos(np.outer(ang, k)), np.sin(np.outer(ang, k))])
        coef = np.linalg.solve(basis.T @ basis, basis.T @ h)  # normal equations: the basis is well conditioned
        rms = float(np.sqrt(np.mean((basis @ coef - h) ** 2)))
        if rms > tolerance * hmax:
            raise SpecError(f"{name}: not representable by a smooth (C²) periodic lift: rms residual of the "
                            f"{harmonics}-harmonic fit is {100 * rms / hmax:.3g} % of max lift "
                            f"(> {100 * tolerance:g} %)")
        return cls(float(coef[0]), tuple(coef[1:harmonics + 1]), tuple(coef[harmonics + 1:]))

    def __call__(self, beta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        beta = np.asarray(beta, dtype=float)
        k = np.arange(1, len(self.a) + 1)
        kb = np.multiply.outer(beta, k)
        c, s, a, b = np.cos(kb), np.sin(kb), np.asarray(self.a), np.asarray(self.b)
        h = self.a0 + c @ a + s @ b
        return h, (s @ (-k * a)) + c @ (k * b), -(c @ (k**2 * a)) - s @ (k**2 * b)


def _event_crank_angles(vt: ValveTrain, kind: str) -> tuple[float, float]:
    """(opening, closing) crank angle [rad] of cylinder 1, 0 at firing TDC, gas-exchange TDC at 2π."""
    if kind == "intake":
        return 2.0 * math.pi - vt.intake_open, 3.0 * math.pi + vt.intake_close
    return math.pi - vt.exhaust_open, 2.0 * math.pi + vt.exhaust_close


def _lift_law(vt: ValveTrain, kind: str) -> PolydyneLift | FourierLift:
    table = getattr(vt, f"{kind}_table_angle")
    if table is not None:
        return FourierLift.fit(table, getattr(vt, f"{kind}_table_lift"), vt.table_harmonics,
                               vt.table_tolerance, name=f"valvetrain.{kind}_lift_table_mm")
    opening, closing = _event_crank_angles(vt, kind)
    if not 0.0 < closing - opening < 2.0 * math.pi:
        raise SpecError(f"valvetrain.{kind} timing: duration {math.degrees(closing - opening):.4g} crank deg "
                        "must lie in (0, 360)")
    cam = 0.5  # 4-stroke cam/crank ratio
    return PolydyneLift(getattr(vt, f"{kind}_max_lift"), cam * 0.5 * (opening + closing),
                        cam * 0.5 * (closing - opening), vt.polydyne_order)


# ----------------------------------------------------------------------------------------------------
# Kinematics per unit cam speed (numbers)
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactGeometry:
    """Speed-independent contact quantities of one cam over cam angle β; speeds are per unit ω_c [m/rad].

    ``radius`` is the equivalent radius of the EHL/Hertz contact [m]; ``sliding``, ``contact`` and
    ``entrainment`` multiply ω_c to give v_s, v_c, v_e [m/s]; ``cos_phi`` the pressure-angle cosine;
    ``roller_accel`` is dω_f/dt / ω_c² [1/rad²] (0 for the tappet).
    """

    beta: np.ndarray
    lift: np.ndarray
    dlift: np.ndarray
    d2lift: np.ndarray
    radius: np.ndarray
    sliding: np.ndarray
    contact: np.ndarray
    entrainment: np.ndarray
    cos_phi: np.ndarray
    roller_accel: np.ndarray


def tappet_geometry(beta, lift_law, base_radius: float) -> ContactGeometry:
    """Flat-tappet kinematics [T18 Eqs A.1–A.9] per unit ω_c.

    v_s/ω_c = R₀ + h (A.2), v_t/ω_c = h″ (A.6), v_c/ω_c = R_c = R₀ + h + h″ (A.7–A.8), v_e/ω_c = ½(R₀ + h
    + 2h″) (A.9, signed: it changes sign near the nose when R₀ + h + 2h″ < 0, docs/errata.md #17); the
    contact point sits at x_a = h′ on the tappet (A.5).
    """
    h, h1, h2 = lift_law(beta)
    rc = base_radius + h + h2
    zeros = np.zeros_like(h)
    return ContactGeometry(np.asarray(beta, float), h, h1, h2, rc, base_radius + h, rc,
                           0.5 * (base_radius + h + 2.0 * h2), np.ones_like(h), zeros)


def roller_geometry(beta, lift_law, base_radius: float, roller_radius: float, offset: float,
                    literal: bool = False) -> ContactGeometry:
    """Translating roller-follower kinematics [T18 Eqs A.10–A.23] per unit ω_c.

    Y = h_of,0 + h with h_of,0 = √((R₀ + R_f)² − e²) (docs/errata.md #15); pressure angle
    φ = atan((h′ − e)/Y) [T18 Eq. A.22]; pitch-curve speed |P′| = √(Y² + (h′ − e)²) = Y/cos φ and signed
    convex curvature κ_p = (Y² + (h′ − e)(2h′ − e) − Y h″)/|P′|³ (pitch point R(−β)(e, Y) in the cam frame);
    equivalent radius R′ = R_f(1 − R_f κ_p), i.e. 1/R′ = 1/ρ_cam + 1/R_f with ρ_cam = 1/κ_p − R_f.

    Corrected speeds (default): the roller's peripheral speed is ω_c·ab′ = ω_c(Y/cos φ − R_f) [T18 Eq. A.12]
    (b′ is the instant centre of cam and follower body), and the entrainment speed relative to the moving
    contact point is ω_c|P′|(1 − R_f κ_p) (the rate the contact runs along the cam profile). ``literal``:
    v_c = v_e = ω_c·ab with ab = Y cos φ − e sin φ − R_f [T18 Eqs A.11, A.18, A.23], as printed.
    """
    h, h1, h2 = lift_law(beta)
    y = math.sqrt((base_radius + roller_radius) ** 2 - offset**2) + h
    slope = h1 - offset
    phi = np.arctan(slope / y)
    speed_pitch = np.sqrt(y**2 + slope**2)
    kappa = (y**2 + slope * (2.0 * h1 - offset) - y * h2) / speed_pitch**3
    radius = roller_radius * (1.0 - roller_radius * kappa)
    if literal:
        ab = y * np.cos(phi) - offset * np.sin(phi) - roller_radius
        contact, entrainment = ab, ab
    else:
        contact, entrainment = speed_pitch - roller_radius, speed_pitch * radius / roller_radius
    accel = _periodic_derivative(contact, beta) / roller_radius
    return ContactGeometry(np.asarray(beta, float), h, h1, h2, radius, np.zeros_like(h), contact, entrainment,
                           np.cos(phi), accel)


def _periodic_derivative(values: np.ndarray, beta) -> np.ndarray:
    """d/dβ of samples on a uniform periodic grid (central differences, wrapping)."""
    step = float(np.mean(np.diff(np.asarray(beta, float))))
    return (np.roll(values, -1) - np.roll(values, 1)) / (2.0 * step)


def contact_geometry(vt: ValveTrain, kind: str, beta) -> ContactGeometry:
    """Kinematics of the ``kind`` cam of cylinder 1 at cam angles ``beta`` for the section's follower, at
    the cam-side follower: lift h_c = h_v/r (`valve_drive`; r = 1 for direct acting)."""
    valve, r = vt.lift_law(kind), vt.rocker_ratio
    law = valve if r == 1.0 else (lambda b: tuple(x / r for x in valve(b)))
    if vt.follower == "flat_tappet":
        return tappet_geometry(beta, law, vt.base_radius)
    return roller_geometry(beta, law, vt.base_radius, vt.roller_radius, vt.offset,
                           literal=vt.roller_kinematics == "literal")


def _check_geometry(vt: ValveTrain, kind: str, samples: int = 4096) -> None:
    """The cam must be realisable: flat tappet convex (R_c > 0) with the contact on the face; roller
    profile not undercut (R′ > 0)."""
    beta = np.arange(samples) * 2.0 * math.pi / samples
    g = contact_geometry(vt, kind, beta)
    i = int(np.argmin(g.radius))
    where = f"valvetrain ({kind} cam, {vt.follower})"
    if g.radius[i] <= 0.0:
        what = "radius of curvature R_c" if vt.follower == "flat_tappet" else "equivalent radius R′ (undercut)"
        raise SpecError(f"{where}: {what} = {g.radius[i] * 1e3:.4g} mm ≤ 0 at cam angle "
                        f"{math.degrees(beta[i]):.1f} deg; increase base_radius_mm or the event duration, "
                        "or reduce the max lift")
    if vt.follower == "flat_tappet":
        reach = float(np.max(np.abs(g.dlift - vt.offset)))
        if reach >= 0.5 * vt.tappet_diameter:
            raise SpecError(f"{where}: the contact point reaches {reach * 1e3:.4g} mm from the tappet axis; "
                            f"valvetrain.tappet_diameter_mm = {vt.tappet_diameter * 1e3:g} must exceed "
                            f"{2e3 * reach:.4g}")


# ----------------------------------------------------------------------------------------------------
# Dynamics and friction (numpy or CasADi)
# ----------------------------------------------------------------------------------------------------


def normal_force(vt: ValveTrain, lift, d2lift, cos_phi, omega_c, gas_force):
    """Raw cam normal force while open [N] [T18 Eqs A.24–A.26], inertia sign corrected (docs/errata.md #4).

    F = r·[A_v(p − p_port) + F_k,0 + k_s h + m·ω_c² h″]/cos φ with F_k = F_k,0 + k_s h [T18 Eq. A.25], h the
    valve lift, m = `ValveTrain.moving_mass` and r the rocker ratio (virtual work across the lever,
    `valve_drive`; r = 1 direct acting); arrays of equal shape (n, z), ``gas_force`` = A_v(p − p_port) [N].
    Closed valve and separation are handled by `cam_load`.
    """
    valve_side = gas_force + vt.spring_preload + vt.spring_rate * lift + vt.moving_mass * d2lift * omega_c**2
    return vt.rocker_ratio * valve_side / cos_phi


def open_weight(lift, open_lift: float):
    """Valve-open weight `smooth_step`(h, h_open/2, 3h_open/2) (numbers): exactly 0 for h ≤ h_open/2
    (base circle), exactly 1 for h ≥ 1.5 h_open, C² in between where the spring load comes on."""
    return smooth_step(np.asarray(lift, float), 0.5 * open_lift, 1.5 * open_lift)


def cam_load(raw, weight, closed_load):
    """Film-law load and contact gate of the physical cam load F = w·F_raw + (1 − w)·F_bc [N].

    ``raw`` (n, z) open-valve force of `normal_force`, ``weight`` (n,) `open_weight`, ``closed_load``
    (n, z) the base-circle preload along the contact normal (0 by default, T18 App. A.3). Returns
    (F_law, gate): F_law = smooth_positive(F, 1 N) > 0 keeps the √ and powers of the EHL laws
    differentiable; gate = `smooth_step`(F, 0, 1 N) is exactly 0 where F ≤ 0 (closed valve without
    preload, separation) and 1 above 1 N, so friction = gate × law(F_law) is exactly 0 without load.
    """
    w = backend.tile_columns(weight, raw.shape[1])
    F = w * raw + (1.0 - w) * closed_load
    return smooth_positive(F, WIDTHS.force), smooth_step(F, 0.0, WIDTHS.force)


def _asperities(vt: ValveTrain, F_N, R, lam):
    """Hertz area, Greenwood–Tripp asperity area and capped load [T18 Eqs 31–34] → (A, A_a, P_a)."""
    E = vt.effective_modulus
    A = tribology.hertz_area(tribology.hertz_half_width(F_N, R, E, vt.cam_width), vt.cam_width)
    fit = vt.asperity_functions == "fit"
    A_a = tribology.asperity_area(A, lam, vt.rho_zeta_sigma, fit)
    E_gt = 0.5 * E if vt.asperity_modulus == "E_star" else E
    P_a = tribology.asperity_load(A, lam, vt.rho_zeta_sigma, vt.sigma_over_zeta, E_gt, fit)
    return A, A_a, tribology.capped_asperity_load(P_a, F_N)


def contact_friction(vt: ValveTrain, F_N, R, v_s, v_e, mu, alpha_pv):
    """Friction force [N] and film thickness h₀ [m] of a cam contact.

    Tappet [T18 Eqs 29–42]: F = τ₀A_a + k_m P_a + τ(A − A_a), τ the (limited) film shear at the sliding
    speed v_s. Roller [T18 Eqs 30, 43–46]: F = τ₀A_a + k_m P_a + Goksem–Hargreaves rolling traction.
    v_e [m/s] is the entrainment speed with the film guard already applied (> 0); R the equivalent radius.
    Returns (friction, h0, lam).
    """
    E = vt.effective_modulus
    h0 = tribology.dowson_higginson_film(R, v_e, F_N, vt.cam_width, E, mu, alpha_pv)
    lam = tribology.film_parameter(h0, vt.roughness)
    A, A_a, P_a = _asperities(vt, F_N, R, lam)
    boundary = tribology.boundary_friction(A_a, P_a, vt.eyring_stress, vt.boundary_coefficient)
    if vt.follower == "flat_tappet":
        p_c = tribology.film_pressure(F_N, P_a, A, A_a)
        mu_c = tribology.barus_viscosity(mu, alpha_pv, p_c)
        tau = tribology.film_shear_stress(mu_c, v_s, h0, p_c, vt.eyring_stress, vt.limiting_shear_slope,
                                          vt.shear_model)
        viscous = tau * (A - A_a)
    else:
        viscous = tribology.goksem_hargreaves_traction(R, v_e, F_N, vt.cam_width, E, mu, alpha_pv)
    return boundary + viscous, h0, lam


@dataclass(frozen=True)
class ContactTraces:
    """Per-angle traces of one cam kind: rows are grid angles, columns cylinders (n, z) [SI: N, m, m/s, W].

    Row i of column k is at cylinder k's own crank angle α_i (engine angle α_i + φ_k), so ``cam_angle`` and
    ``lift`` (cylinder 1's) serve all columns.

    ``cam_angle``, ``lift`` (n,) numbers (``lift`` is the valve lift); ``speed`` the speed multiplying the
    cam-contact friction force; ``power`` the cam-contact friction power, ``pin_power`` the roller-pin
    bearing's, ``pivot_power`` the lever pivot's (`valve_drive`); ``mean_power`` the cycle-averaged sum of the
    three for one valve per cylinder, (z,) numpy or (1, z) CasADi; ``roller_traction`` the tangential force
    needed to accelerate the roller (I_f dω_f/dt / R_f; 0 for the tappet).
    """

    cam_angle: np.ndarray
    lift: np.ndarray
    normal_force: Any
    normal_force_raw: Any
    film_thickness: Any
    film_parameter: Any
    friction_force: Any
    speed: Any
    power: Any
    pin_power: Any
    pivot_power: Any
    mean_power: Any
    roller_traction: Any


@dataclass(frozen=True)
class ValveTrainTraces:
    """Traces of the intake and exhaust contacts and the total valve-train friction power [W]."""

    intake: ContactTraces
    exhaust: ContactTraces
    total_power: Any

    @property
    def separated(self) -> bool:
        """True if the follower leaves the cam anywhere while a valve is open (numeric traces only)."""
        if backend.is_symbolic(self.intake.normal_force_raw, self.exhaust.normal_force_raw):
            raise ModelError("ValveTrainTraces.separated needs numeric traces; evaluate the CasADi expression "
                             "normal_force_raw (< 0 while open means separation) instead")
        return any(bool(np.any(np.asarray(t.normal_force_raw)[np.asarray(t.lift) > 0] < 0.0))
                   for t in (self.intake, self.exhaust))


def _kind_traces(vt: ValveTrain, kind: str, grid: CycleGrid, omega, mu, alpha_pv, p_own, p_port, conv):
    beta = grid.cam_ratio * grid.alpha
    geo = contact_geometry(vt, kind, beta)
    r = vt.rocker_ratio
    z = p_own.shape[1]
    omega_c = grid.cam_ratio * omega
    area = 0.25 * math.pi * getattr(vt, f"{kind}_valve_diameter") ** 2
    tile = lambda a: conv(backend.tile_columns(a, z))  # noqa: E731
    raw = normal_force(vt, tile(r * geo.lift), tile(r * geo.d2lift), tile(geo.cos_phi), omega_c,
                       area * (p_own - p_port))
    preload = vt.base_circle_preload * tile(1.0 / geo.cos_phi)
    F_N, gate = cam_load(raw, conv(open_weight(r * geo.lift, vt.open_lift)), preload)
    xp = backend.namespace(F_N)
    surface, sliding = vt.bucket_rotation  # rotating bucket: tappet surface and sliding per unit v_s
    v_e = xp.sqrt((omega_c * (tile(geo.entrainment) + 0.5 * surface * tile(geo.sliding))) ** 2
                  + vt.entrainment_floor**2)
    v_s = sliding * omega_c * tile(np.abs(geo.sliding))
    friction, h0, lam = contact_friction(vt, F_N, tile(geo.radius), v_s, v_e, mu, alpha_pv)
    friction = gate * friction
    load = gate * F_N
    if vt.power_speed == "contact":
        speed = omega_c * tile(np.abs(geo.contact))
    elif vt.follower == "flat_tappet":
        speed = v_s
    else:
        speed = omega_c * tile(np.abs(geo.entrainment))
    power = friction * speed
    pin = 0.0 * power
    if vt.follower == "roller":
        rolling = omega_c * tile(np.abs(geo.contact))
        if vt.roller_slip:
            rolling, slip_power = _roller_slip(vt, grid, omega, omega_c * tile(geo.contact), load, gate, F_N,
                                               tile(geo.radius), xp)
            power = power + slip_power
        pin = valve_drive.pin_power(load, rolling, vt.pin_friction, vt.roller_pin_radius, vt.roller_radius)
    factor = valve_drive.pivot_reaction_factor(vt.layout, r)
    pivot = valve_drive.pivot_power(load * tile(geo.cos_phi), omega_c * tile(np.abs(geo.dlift)), vt.pivot_friction,
                                    vt.pivot_radius, vt.rocker_cam_arm, factor)
    inertia = 0.5 * vt.roller_mass * vt.roller_radius**2 if vt.follower == "roller" else 0.0
    traction = inertia / vt.roller_radius * omega_c**2 * tile(geo.roller_accel)
    return ContactTraces(beta, r * geo.lift, load, raw, h0, lam, friction, speed, power, pin, pivot,
                         grid.mean(power + pin + pivot), traction)


def _roller_slip(vt: ValveTrain, grid: CycleGrid, omega, v_roll, load, gate, F_N, R, xp):
    """(actual roller surface speed |ω_f|R_f, slip power gate·|F·v_slip|) of `valve_drive.roller_slip`; the
    traction limit is the limiting shear of the Hertz contact τ₀A + κF [T18 Eq. 40, Bair & Winer 1979]."""
    area = tribology.hertz_area(tribology.hertz_half_width(F_N, R, vt.effective_modulus, vt.cam_width), vt.cam_width)
    limit = gate * (vt.eyring_stress * area + vt.limiting_shear_slope * F_N)
    inertia = 0.5 * vt.roller_mass * vt.roller_radius**2
    dt = grid.period / grid.n_samples / omega
    omega_f, force, v_slip = valve_drive.roller_slip(v_roll / vt.roller_radius, dt,
                                                     vt.pin_friction * load * vt.roller_pin_radius, limit, inertia,
                                                     vt.roller_radius, xp, 1e-3 * WIDTHS.force)
    return xp.fabs(omega_f) * vt.roller_radius, gate * xp.fabs(force * v_slip)


def _check_inputs(alpha, omega, mu, alpha_pv, p_cyl, grid: CycleGrid, firing_angles) -> None:
    if grid.strokes != 4:
        raise SpecError(f"valvetrain: grid.strokes = {grid.strokes}: the valve timing is defined for 4-stroke only")
    if backend.is_symbolic(alpha):
        raise DataError("valvetrain_power: alpha must be the numeric crank-angle grid")
    a = np.asarray(alpha, dtype=float)
    if a.shape != (grid.n_samples,) or not np.allclose(a, grid.alpha, atol=1e-9):
        raise DataError(f"valvetrain_power: alpha (shape {a.shape}) must equal grid.alpha ({grid.n_samples} "
                        f"samples over {math.degrees(grid.period):g} deg)")
    z = len(firing_angles)
    if p_cyl.shape != (grid.n_samples, z):
        raise DataError(f"valvetrain_power: p_cyl has shape {tuple(p_cyl.shape)}; expected "
                        f"({grid.n_samples}, {z}) = (grid samples, cylinders of firing_angles)")
    for name, value in (("omega", omega), ("mu", mu), ("alpha_pv", alpha_pv)):
        backend.check_input(value, f"valvetrain_power: {name}")
    backend.check_input(p_cyl, "valvetrain_power: p_cyl (absolute pressure) [Pa]")


def valvetrain_power(vt: ValveTrain, alpha, omega, mu, alpha_pv, p_cyl, grid: CycleGrid, firing_angles,
                     p_intake_port=None, p_exhaust_port=None) -> tuple[Any, ValveTrainTraces]:
    """Cycle-averaged valve-train friction power [W] and traces [T18 Eq. 47, docs/errata.md #1, #16].

    N_fr,valv = N_IV·mean_k ⟨P_int,k⟩ + N_EV·mean_k ⟨P_exh,k⟩, ⟨·⟩ = (1/4π)∮ dα, P = F_fr·|v| ≥ 0 per
    contact. Inputs: ``alpha`` = grid.alpha [rad]; ``omega`` crank speed [rad/s] (> 0); ``mu`` oil
    viscosity [Pa·s]; ``alpha_pv`` pressure–viscosity coefficient [1/Pa]; ``p_cyl`` (n, z) absolute
    cylinder pressures [Pa] over engine crank angle; ``firing_angles`` (z,) firing TDC of each cylinder
    [rad]; port pressures [Pa] default to the section's. ``omega``, ``mu``, ``alpha_pv``, ``p_cyl`` and
    the port pressures may be CasADi symbols (MX/SX); the result is then symbolic.
    """
    _check_inputs(alpha, omega, mu, alpha_pv, p_cyl, grid, firing_angles)
    symbolic = backend.is_symbolic(omega, mu, alpha_pv, p_cyl, p_intake_port, p_exhaust_port)
    sym_type = next((type(v) for v in (omega, mu, alpha_pv, p_cyl, p_intake_port, p_exhaust_port)
                     if backend.is_symbolic(v)), None)
    conv = (lambda a: sym_type(ca.DM(np.asarray(a, float)))) if symbolic else (lambda a: np.asarray(a, float))
    p_own = grid.own_frame(p_cyl if backend.is_symbolic(p_cyl) else conv(p_cyl), firing_angles)
    ports = {"intake": vt.intake_port_pressure if p_intake_port is None else p_intake_port,
             "exhaust": vt.exhaust_port_pressure if p_exhaust_port is None else p_exhaust_port}
    traces = {k: _kind_traces(vt, k, grid, omega, mu, alpha_pv, p_own, ports[k], conv) for k in KINDS}
    xp = backend.CA if symbolic else backend.NP
    z = len(firing_angles)
    total = (vt.n_intake_valves * xp.sum_cols(traces["intake"].mean_power)
             + vt.n_exhaust_valves * xp.sum_cols(traces["exhaust"].mean_power)) / z
    if not symbolic:
        total = float(backend.finite(total, "valvetrain total power").reshape(-1)[0])
        for k, t in traces.items():
            backend.finite(t.power, f"valvetrain {k} friction power")
    return total, ValveTrainTraces(traces["intake"], traces["exhaust"], total)


# ----------------------------------------------------------------------------------------------- component

def valvetrain_component(vt: ValveTrain, grid: CycleGrid, mu, alpha_pv: float, p_cyl, firing_angles,
                         name: str = "valvetrain") -> Component:
    """Acausal valve train: cams and followers of every valve [T18 Eqs. 24–47, App. A].

    Flange ``shaft`` (crank speed ω); outputs ``power`` [W] = N_fr,valv of `valvetrain_power` and
    ``film_parameter`` (n, 2z) λ traces of the intake then exhaust cams [-]. mu [Pa·s] and p_cyl (n, z) [Pa]
    are symbols of the lubricant and mechanism; alpha_pv [1/Pa]; firing_angles (z,) [rad].
    """
    c = Component(name)
    shaft = c.add_port(Flange("shaft"))
    power, traces = valvetrain_power(vt, grid.alpha, shaft.speed, mu, alpha_pv, p_cyl, grid, firing_angles)
    shaft.power = power
    c.output("power", power, unit="W", description="valve-train friction power N_fr,valv")
    lam = ca.horzcat(traces.intake.film_parameter, traces.exhaust.film_parameter)
    c.output("film_parameter", lam, description="film parameter λ traces of the intake and exhaust cams")
    return c
