"""Test-bench data: data model (`data`), readers (`read`), writer (`write`), MDF4 input (`mdf`) and the
experimental N_fr + N_a (`experimental`); the layout is described in docs/bench_data.md."""

from .data import (
    ANGLE,
    CHANNELS,
    COMMENT,
    CYCLE,
    CYLINDER,
    P_CYL,
    POINT_ID,
    PRESSURE,
    BenchData,
    Channel,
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
    "CHANNELS",
    "COMMENT",
    "CYCLE",
    "CYLINDER",
    "MDF_UNIT_SPELLINGS",
    "POINT_ID",
    "PRESSURE",
    "P_CYL",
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
