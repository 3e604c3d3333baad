"""Coverage of the 95 % intervals of `mechloss calibrate --free` with a free physical parameter.

The suite checks coverage for Eq-65 factors (tests/test_identification.py, linear in the free keys, fast);
this study does it for a nonlinear mix: the top-ring tangential force and the bearing factor, fitted to
the total loss and the piston and bearing channels of a virtual engine with known truth (6 map points,
180 samples, inter-ring pressures as fixed fractions of p_cyl). Each draw adds the bench-side errors of
[T18 Table 2] (torque 0.5 N·m, pressure gain 0.3 %, pegging, white noise, 0.01 bar resolution) and 2 %
component channels; the NLP is built once and re-solved (`identification.ParameterProblem`). Every fit
evaluates the model and its Jacobian: a few seconds per draw.

Run: python examples/coverage_study.py [--seeds 100]
"""

import argparse
import dataclasses

import numpy as np
from scipy import stats

from mechloss_casadi import EngineLossModel, ModelOptions, load_engine
from mechloss_casadi import parameters as prm
from mechloss_casadi import virtual_bench as vb
from mechloss_casadi.identification import ParameterProblem
from mechloss_casadi.points import reference_map

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seeds", type=int, default=100)
args = parser.parse_args()

truth_values = {"calibration.k_bear": 1.3, "piston.top.tangential_force_N": 18.0}
spec = load_engine("tormos2018")
true = prm.edited_spec(spec, truth_values)
points = reference_map(spec).iloc[::5].reset_index(drop=True)
model = EngineLossModel(true, ModelOptions(n_samples=180))
p = model.traces(points)["p_cyl"]
interring = {"p_v2": 1e5 + 0.3 * (p - 1e5), "p_v3": 1e5 + 0.05 * (p - 1e5)}
truth = vb.model_truth(model, points, factors=true.calibration, seal_torque_per_speed=0.0, interring=interring)
traces = {k: truth.traces[k] for k in ("p_cyl", "p_v2", "p_v3")}
channels = ("N_total", "piston", "bearings")
problem = ParameterProblem(spec, list(truth_values), truth.points, traces, channels)   # starts at the engine's
theta = np.array([truth_values[k] for k in problem.keys])
noise = dataclasses.replace(vb.Noise(), speed_rpm=0.0, fuel_relative=0.0, temperature_K=0.0, p_rail_relative=0.0,
                            coolant_flow_relative=0.0)
covered = np.zeros(len(theta), int)
for seed in range(args.seeds):
    bench = vb.measure(truth, model, noise, seed=seed, components=True)
    data = {"N_total": (bench.experimental_loss_power(), bench.experimental_loss_sigma())}
    data |= {c: (bench.points[f"N_{c}"].to_numpy(), bench.points[f"sigma_N_{c}"].to_numpy()) for c in channels[1:]}
    lo, hi = problem.fit(data).fit.ci95.T
    covered += (lo <= theta) & (theta <= hi)
low, high = stats.binom.ppf([0.0005, 0.9995], args.seeds, 0.95)
for key, k in zip(problem.keys, covered, strict=True):
    print(f"{key}: {k} of {args.seeds} intervals cover the truth ({100 * k / args.seeds:.1f} %; central 99.9 % of "
          f"Binomial({args.seeds}, 0.95): {low:.0f}-{high:.0f})")
