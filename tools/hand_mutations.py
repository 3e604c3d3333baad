"""A fresh set of hand-written single-line bugs, each applied alone to a copy of the package, run against the
module's own test files: which test (if any) catches it.

    python tools/hand_mutations.py [--set first|second|all] [--workdir DIR]

The set differs from the bugs of issue 17 and from the CI sample (tests/test_mutation_sample.py). Each row:
file, original text (must occur once), mutated text, the test files run (the module's targeted subset).
Prints one line per mutation (CAUGHT by <first failing test> / SURVIVED) and the total; docs/testing.md
records the result and judges whether each catch is a real check.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TRIBO = ["tests/test_tribology.py", "tests/test_independent_valvetrain.py", "tests/test_valvetrain.py"]
VALVE = ["tests/test_valvetrain.py", "tests/test_independent_valvetrain.py"]
PISTON = ["tests/test_piston.py", "tests/test_independent_traces.py"]
BEAR = ["tests/test_bearings.py"]
ENGINE = ["tests/test_kinematics.py", "tests/test_dynamics.py", "tests/test_pressure.py", "tests/test_blowby.py",
          "tests/test_independent_traces.py"]
CALIB = ["tests/test_calibration.py", "tests/test_independent_calibration.py"]
MODEL = ["tests/test_model.py"]
PUMPS = ["tests/test_pumps.py", "tests/test_auxiliaries.py"]

#: first set (2026-12-15, 37 bugs)
FIRST: list[tuple[str, str, str, list[str]]] = [
    # tribology
    ("tribology.py", "return 2.0 / ((1.0 - nu1**2) / E1", "return 1.0 / ((1.0 - nu1**2) / E1", TRIBO),
    ("tribology.py", "xp.power(W, -0.13)", "xp.power(W, 0.13)", TRIBO),
    ("tribology.py", "return 2.65 * R * xp.power(U, 0.7)", "return 2.56 * R * xp.power(U, 0.7)", TRIBO),
    ("tribology.py", "xp.sqrt(8.0 * F_N * R / (math.pi * E_eff * L))", "xp.sqrt(4.0 * F_N * R / (math.pi * E_eff * L))",
     TRIBO),
    ("tribology.py", "    return 2.0 * b * L", "    return b * L", TRIBO),
    ("tribology.py", "return mu * xp.exp(alpha_pv * p)", "return mu * xp.exp(-alpha_pv * p)", TRIBO),
    ("tribology.py", "return tau0 * A_a + k_m * P_a", "return tau0 * A_a + k_m * A_a", TRIBO),
    ("tribology.py", "return (F_N - P_a) / (A - A_a)", "return (F_N - P_a) / A", TRIBO),
    ("tribology.py", "return xp.sqrt(sigma1**2 + sigma2**2)", "return sigma1 + sigma2", TRIBO),
    ("tribology.py", "CAP_EXPONENT = 8", "CAP_EXPONENT = 2", TRIBO),
    # valve train
    ("components/valvetrain.py", "h, h1, h2, rc, base_radius + h, rc,", "h, h1, h2, rc, rc, rc,", VALVE),
    ("components/valvetrain.py", "0.5 * (base_radius + h + 2.0 * h2)", "0.5 * (base_radius + h + h2)", VALVE),
    ("components/valvetrain.py", "- y * h2) / speed_pitch**3", "+ y * h2) / speed_pitch**3", VALVE),
    ("components/valvetrain.py", "radius = roller_radius * (1.0 - roller_radius * kappa)",
     "radius = roller_radius * (1.0 + roller_radius * kappa)", VALVE),
    ("components/valvetrain.py", "area = 0.25 * math.pi * getattr(vt,", "area = math.pi * getattr(vt,", VALVE),
    ("components/valvetrain.py", "    omega_c = grid.cam_ratio * omega\n", "    omega_c = omega\n", VALVE),
    ("components/valvetrain.py", "+ vt.entrainment_floor**2)", "+ vt.entrainment_floor)", VALVE),
    ("components/valvetrain.py", "mean_power)) / z", "mean_power))", VALVE),
    # piston
    ("components/piston.py", "return 2.0 * math.pi * self.tangential_force", "return math.pi * self.tangential_force",
     PISTON),
    ("components/piston.py", "    area = math.pi * bore * ring.height\n", "    area = math.pi * ring.height\n", PISTON),
    ("components/piston.py", "return coefficient * xp.sqrt(math.pi * bore * mu",
     "return coefficient * xp.sqrt(bore * mu", PISTON),
    ("components/piston.py", "grid.mean(m * traces.speed_magnitude)", "grid.mean(m)", PISTON),
    ("components/piston.py", "return mu * smooth_abs(speed, width) / load_per_length",
     "return mu * smooth_abs(speed, width) * load_per_length", PISTON),
    # bearings
    ("components/bearings.py", "return 8.0 * load * clearance**2", "return 4.0 * load * clearance**2", BEAR),
    ("components/bearings.py", "return 2.0 * math.pi / xp.sqrt(1.0 - eps**2)", "return 2.0 * math.pi / (1.0 - eps**2)",
     BEAR),
    # engine: kinematics, dynamics, pressure, traces
    ("engine/kinematics.py", "return 0.5 * self.stroke", "return self.stroke", ENGINE),
    ("engine/dynamics.py", "inertia = -masses.reciprocating * kin.acceleration",
     "inertia = masses.reciprocating * kin.acceleration", ENGINE),
    ("engine/dynamics.py", "centrifugal = masses.rotating * geom.crank_radius * omega**2",
     "centrifugal = masses.rotating * geom.crank_radius * omega", ENGINE),
    ("engine/pressure.py", "heat = c.net_heat_release_fraction * fuel_mass_per_cycle * c.lower_heating_value",
     "heat = fuel_mass_per_cycle * c.lower_heating_value", ENGINE),
    ("engine/traces.py", "rho_cc = bb.crankcase_pressure / (R_GAS * bb.crankcase_temperature)",
     "rho_cc = bb.crankcase_pressure / (R_GAS * bb.gas_temperature)", ENGINE),
    # calibration
    ("calibration.py", "    dof = m - p\n", "    dof = m\n", CALIB),
    ("calibration.py", "cov = s2 * np.linalg.inv(j_theta.T @ j_theta)", "cov = np.linalg.inv(j_theta.T @ j_theta)",
     CALIB),
    ("calibration.py", "raw[:, i] * factors[i] for i in range(len(FRICTION), len(COMPONENTS))",
     "raw[:, i] * factors[i] for i in range(len(FRICTION) + 1, len(COMPONENTS))", CALIB),
    ("calibration.py", "\"relative_error\": resid / y}", "\"relative_error\": resid / modelled}", CALIB),
    ("calibration.py", "raw[:, 0] * speed, raw[:, 1], raw[:, 2]]",
     "raw[:, 0] * speed / (2 * np.pi), raw[:, 1], raw[:, 2]]", CALIB),
    # model
    ("model.py", "return [k[\"k1_pis\"] + k[\"k2_pis\"] * speed,",
     "return [k[\"k1_pis\"] * k[\"k2_pis\"] * speed,", MODEL),
    ("cycle.py", "return speed / (2.0 * math.pi) * 2.0 / strokes", "return speed / (2.0 * math.pi) / strokes", MODEL),
]

#: second, fresh set (issue 17 "checked by", third round): none of them in the first set, the issue or the CI sample
SECOND: list[tuple[str, str, str, list[str]]] = [
    # physics
    ("tribology.py", "return mu * v_e / (E_eff * R), alpha_pv * E_eff, F_N / (E_eff * R * L)",
     "return mu * v_e / (E_eff * R), alpha_pv * E_eff, F_N / (E_eff * R)", TRIBO),
    ("tribology.py", "xp.power(W, 0.0126) * R * L", "xp.power(W, -0.0126) * R * L", TRIBO),
    ("components/bearings.py", "xp.sqrt(math.pi**2 * s**2 + 16.0 * eps**2)",
     "xp.sqrt(math.pi**2 * s**2 + 4.0 * eps**2)",
     BEAR),
    ("components/piston.py", "mixed = c.f0 + (c.f_cr - c.f0) * low / c.S_cr",
     "mixed = c.f0 + (c.f0 - c.f_cr) * low / c.S_cr",
     PISTON),
    ("components/piston.py", "S = duty_parameter(mu, v, normal / (math.pi * bore), w)",
     "S = duty_parameter(mu, v, normal / bore, w)", PISTON),
    ("components/valvetrain.py", "vt.spring_rate * lift + vt.moving_mass * d2lift * omega_c**2",
     "vt.spring_rate * lift - vt.moving_mass * d2lift * omega_c**2", VALVE),
    ("components/oil_pump.py", "reg_pow(v_lpm, 2.0 - k3, WIDTHS.volume_flow / LPM)",
     "reg_pow(v_lpm, 2.0 + k3, WIDTHS.volume_flow / LPM)", PUMPS),
    ("components/coolant_pump.py", "return self.circuit_dp / self.circuit_flow**2",
     "return self.circuit_dp / self.circuit_flow", PUMPS),
    ("components/fuel_pump.py", "return flow * p_rail / efficiency", "return flow * p_rail * efficiency", PUMPS),
    ("engine/kinematics.py", "rod_angular_velocity=omega * terms[\"dphi\"]", "rod_angular_velocity=terms[\"dphi\"]",
     ENGINE),
    ("engine/dynamics.py", "    side = piston * t[\"tan_phi\"]\n", "    side = piston * t[\"sec_phi\"]\n", ENGINE),
    ("engine/dynamics.py", "split[idx, throws] = split[idx, throws + 1] = 0.5",
     "split[idx, throws] = split[idx, throws + 1] = 1.0",
     ENGINE),
    ("engine/blowby.py", "r_crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))",
     "r_crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma + 1.0))", ENGINE),
    # trace building (synthetic pressure, inter-ring traces)
    ("engine/pressure.py", "return 1.0 - np.exp(-WIEBE_A * z ** (shape + 1.0))",
     "return 1.0 - np.exp(-WIEBE_A * z ** shape)", ENGINE),
    ("engine/pressure.py", "speed_factor = (speed / c.reference_speed) ** c.duration_speed_exponent",
     "speed_factor = (c.reference_speed / speed) ** c.duration_speed_exponent", ENGINE),
    ("engine/pressure.py", "* x_b * min(fuel_mass / c.reference_fuel, 1.0)",
     "* x_b * max(fuel_mass / c.reference_fuel, 1.0)",
     ENGINE),
    ("engine/pressure.py", "np.cumsum(n_mid * np.diff(lnV))", "np.cumsum((n_mid - 1.0) * np.diff(lnV))", ENGINE),
    ("engine/traces.py", "boost = boost_for_load(spec.full_load, points[\"speed\"].to_numpy(),",
     "boost = boost_for_load(spec.full_load, points[\"speed\"].to_numpy() * 30 / math.pi,", ENGINE),
    ("engine/traces.py", "own = np.moveaxis(grid.own_frame(p_cyl, angles), 0, 1).reshape(n, m * z)",
     "own = grid.own_frame(p_cyl, angles).reshape(n, m * z)",
     ENGINE),
    ("engine/traces.py", "rail = float(p_rail) if spec.fuel_pump.has_rail else None", "rail = None", ENGINE),
    # model assembly
    ("model.py", "n_a = ca.sum1(power[len(FRICTION):])", "n_a = ca.sum1(power[len(FRICTION) + 1:])", MODEL),
    ("model.py", "fmep = power / (self._outside(geom.displacement, params) * cycles_per_s)",
     "fmep = power / self._outside(geom.displacement, params)", MODEL),
    # calibration
    ("calibration.py", "j_theta = sol[\"J_x\"] / problem.nominal[None, :]",
     "j_theta = sol[\"J_x\"] * problem.nominal[None, :]",
     CALIB),
    ("calibration.py", "std = np.sqrt(np.clip(np.diag(cov), 0.0, None))",
     "std = np.clip(np.diag(cov), 0.0, None)", CALIB),
    ("calibration.py", "modelled = y + r * problem.sigma", "modelled = y + r", CALIB),
    ("calibration.py", "ss_tot = float(np.sum((y - y.mean()) ** 2))", "ss_tot = float(np.sum(y ** 2))", CALIB),
    ("calibration.py", "range(len(FRICTION), len(COMPONENTS))", "range(len(FRICTION) + 1, len(COMPONENTS))", CALIB),
    ("calibration.py", "raw[:, 0] * speed, raw[:, 1], raw[:, 2]])   # ∂ŷ/∂θ",
     "raw[:, 1] * speed, raw[:, 1], raw[:, 2]])   # ∂ŷ/∂θ",
     CALIB),
]
SETS = {"first": FIRST, "second": SECOND}


def _sandbox(root: Path) -> None:
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    for name in ("mechloss_casadi", "tests"):
        shutil.copytree(ROOT / name, root / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")


def run(workdir: Path, mutations: list[tuple[str, str, str, list[str]]]) -> int:
    _sandbox(workdir)
    caught = 0
    for k, (path, original, mutated, tests) in enumerate(mutations, 1):
        source = workdir / "mechloss_casadi" / path
        text = source.read_text()
        if text.count(original) != 1:
            print(f"{k:2d} {path}: ORIGINAL NOT UNIQUE/PRESENT: {original!r}", flush=True)
            continue
        source.write_text(text.replace(original, mutated))
        try:
            out = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                                 cwd=workdir, capture_output=True, text=True, timeout=1800)
        finally:
            source.write_text(text)
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out.stdout, flags=re.M)
        verdict = f"CAUGHT by {failed[0]}" if out.returncode in (1, 2) and failed else (
            "SURVIVED" if out.returncode == 0 else f"ERROR rc={out.returncode}")
        caught += verdict.startswith("CAUGHT")
        print(f"{k:2d} {path}: {mutated.strip()[:70]!r} -> {verdict}", flush=True)
    print(f"caught {caught} of {len(mutations)}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/mechloss_hand_mutations"))
    ap.add_argument("--set", choices=[*SETS, "all"], default="all", help="which set of bugs (default: all)")
    args = ap.parse_args()
    return run(args.workdir, FIRST + SECOND if args.set == "all" else SETS[args.set])


if __name__ == "__main__":
    raise SystemExit(main())
