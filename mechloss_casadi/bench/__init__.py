"""Test-bench data: data model (`data`), readers (`read`), writer (`write`), MDF4 input (`mdf`) and the
experimental N_fr + N_a (`experimental`); the layout is described in docs/bench_data.md. The channels (units,
physical ranges, default uncertainties) are those of the one vocabulary `channels.CHANNELS`."""

from ..channels import CHANNELS, P_CYL, POINT_ID, Channel
from .data import (
    ANGLE,
    BENCH_CHANNELS,
    COMMENT,
    CYCLE,
    CYLINDER,
    PRESSURE,
    REQUIRED,
    BenchData,
    Sigma,
    distinct_points,
    parse_uncertainty,
    validate_for_calibration,
)
from .experimental import imep_of_traces, own_frame
from .mdf import MDF_UNIT_SPELLINGS, load_mdf
from .read import bench_from_frames, load_bench, read_points, read_traces
from .write import write_bench

__all__ = [
    "ANGLE",
    "BENCH_CHANNELS",
    "CHANNELS",
    "COMMENT",
    "CYCLE",
    "CYLINDER",
    "MDF_UNIT_SPELLINGS",
    "POINT_ID",
    "PRESSURE",
    "P_CYL",
    "REQUIRED",
    "BenchData",
    "Channel",
    "Sigma",
    "bench_from_frames",
    "distinct_points",
    "imep_of_traces",
    "load_bench",
    "load_mdf",
    "own_frame",
    "parse_uncertainty",
    "read_points",
    "read_traces",
    "validate_for_calibration",
    "write_bench",
]
