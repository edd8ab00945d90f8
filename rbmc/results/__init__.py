"""Run directories, per-trial records (Parquet) and summaries (JSON), all written atomically."""

from rbmc.results.io import (
    RESULTS_FORMAT as RESULTS_FORMAT,
    SEAL as SEAL,
    read_json as read_json,
    read_parquet as read_parquet,
    seal_cell as seal_cell,
    seal_problem as seal_problem,
    sha256_file as sha256_file,
    verify_cell_files as verify_cell_files,
    write_json as write_json,
    write_parquet as write_parquet,
)
from rbmc.results.provenance import provenance as provenance
from rbmc.results.summary import rates as rates, summarise as summarise, wilson as wilson
