"""A fixed sample of mutation testing that runs in CI: fourteen hand-written single-line bugs, each applied alone to a
copy of the package in a temporary folder, must each make the independent check written for it fail.

The full mutation runs (mutmut, per module) are slow and documented in docs/testing.md; this sample keeps the
independent checks honest on every run: if a refactoring makes one of them blind to its bug, this test says
which. Each mutation names the file, the exact source line, its replacement and the test that must catch it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
VT = "tests/test_independent_valvetrain.py"
TR = "tests/test_independent_traces.py"
CAL = "tests/test_independent_calibration.py"

#: (file, original text, mutated text, test node that must fail)
MUTATIONS: list[tuple[str, str, str, str]] = [
    ("tribology.py", "return math.pi**2 * rho_zeta_sigma**2 * A * F2", "return math.pi * rho_zeta_sigma**2 * A * F2",
     f"{VT}::test_flat_tappet_contact_by_hand"),
    ("tribology.py", "return 4.318 / alpha_pv * xp.power(G * U, 0.658)",
     "return 4.138 / alpha_pv * xp.power(G * U, 0.658)",
     f"{VT}::test_offset_roller_contact_by_hand_at_nonzero_pressure_angle"),
    ("tribology.py", "return 0.5 * xp.erfc(lam / math.sqrt(2.0))", "return 0.5 * xp.erfc(lam / 2.0)",
     f"{VT}::test_asperity_functions_by_own_quadrature"),
    ("components/valvetrain.py", "return vt.rocker_ratio * valve_side / cos_phi",
     "return vt.rocker_ratio * valve_side * cos_phi",
     f"{VT}::test_offset_roller_contact_by_hand_at_nonzero_pressure_angle"),
    ("components/valvetrain.py", "speed = omega_c * tile(np.abs(geo.entrainment))",
     "speed = omega_c * tile(np.abs(geo.contact))",
     f"{VT}::test_offset_roller_contact_by_hand_at_nonzero_pressure_angle"),
    ("engine/traces.py", "fuel_per_cycle = points[\"fuel\"].to_numpy() / (geom.cylinders * cycles_per_s)",
     "fuel_per_cycle = points[\"fuel\"].to_numpy() / (geom.cylinders * cycles_per_s * 2.0)",
     f"{TR}::test_fuel_per_cycle_through_indicated_work"),
    ("engine/traces.py", "(1, geom.cylinders)), tdc, inverse=True)", "(1, geom.cylinders)), tdc, inverse=False)",
     f"{TR}::test_each_cylinder_is_cylinder_1_shifted_by_its_firing_angle"),
    ("engine/traces.py", "reshape(m, z).sum(axis=1) / rho_cc", "reshape(m, z).mean(axis=1) / rho_cc",
     f"{TR}::test_multi_point_blowby_equals_one_call_per_point_and_cylinder"),
    ("components/piston.py", "\"second\": (p2, p3)", "\"second\": (p2, pc)",
     f"{TR}::test_each_ring_is_loaded_by_its_own_pressure_difference"),
    ("calibration.py", "half = stats.t.ppf(0.975, dof)", "half = stats.t.ppf(0.95, dof)",
     f"{CAL}::test_interval_half_width_is_students_t_975_times_std_error"),
    ("engine/traces.py", "boost = boost_for_load(spec.full_load, points[\"speed\"].to_numpy(),",
     "boost = boost_for_load(spec.full_load, points[\"speed\"].to_numpy() * 30 / math.pi,",
     f"{TR}::test_synthetic_trace_starts_compression_at_the_full_load_boost_of_its_speed"),
    ("engine/traces.py", "rail = float(p_rail) if spec.fuel_pump.has_rail else None", "rail = None",
     f"{TR}::test_synthetic_trace_burns_with_the_points_own_rail_pressure"),
    ("components/bearings.py", "rod_bearing_speed(omega, rod_angular_velocity, section.include_rod_rotation)",
     "rod_bearing_speed(omega, section.include_rod_rotation)",
     "tests/test_mutation_survivors.py::test_bearing_component_rod_film_uses_the_speed_relative_to_the_rod_eye"),
    ("calibration.py", "        sigma = np.abs(measured)\n", "        sigma = sigma\n",
     f"{CAL}::test_relative_weighting_equals_lstsq_weighted_by_the_measurement"),
]


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory) -> Path:
    """A copy of the package, its tests and the pytest configuration, importable from its own folder."""
    root = tmp_path_factory.mktemp("mutants")
    shutil.copytree(ROOT / "mechloss_casadi", root / "mechloss_casadi",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests", root / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    return root


def _run(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, *args], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_sandbox_imports_its_own_copy(sandbox):
    out = _run(sandbox, "-c", "import mechloss_casadi; print(mechloss_casadi.__file__)")
    assert Path(out.stdout.strip()).is_relative_to(sandbox), out.stdout + out.stderr


@pytest.mark.slow  # ~60 s CPU for the fourteen (one pytest process each); minutes on loaded shared cores
@pytest.mark.parametrize(("path", "original", "mutated", "test"), MUTATIONS,
                         ids=[f"{m[0]}:{m[2][:40]}" for m in MUTATIONS])
def test_mutation_is_caught(sandbox, path, original, mutated, test):
    source = sandbox / "mechloss_casadi" / path
    text = source.read_text()
    assert text.count(original) == 1, f"{path}: the mutated line is no longer unique or present: {original!r}"
    source.write_text(text.replace(original, mutated))
    try:
        out = _run(sandbox, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", test)
    finally:
        source.write_text(text)
    assert out.returncode == 1, f"mutation survived ({path}: {mutated!r}):\n{out.stdout[-2000:]}"
