"""Studies: grids of campaigns (conditions x scenarios x methods) on common random numbers.

``avo-verify study SPEC --out DIR`` runs :func:`run_study`. The spec and the grid are in
:mod:`~avo_verify.study.spec`, the sweep keys in :mod:`~avo_verify.study.sweep`, the store in
:mod:`~avo_verify.study.store`, ``study.csv`` in :mod:`~avo_verify.study.table`, the computed
statements in :mod:`~avo_verify.study.statements`, the runner in :mod:`~avo_verify.study.run`;
the report is :mod:`reports.study`.
"""

from .run import StudyOutcome, run_study, summarize_point
from .spec import FamilySupport, GridPoint, StudyError, StudySpec, Sweep, load_study, parse_study
from .statements import compute_statements
from .store import STUDY_DB_NAME, StudyStore
from .sweep import apply_sweep, known_keys
from .table import STUDY_CSV_NAME, read_study_csv, read_study_episodes_csv, study_columns

__all__ = [
    "STUDY_CSV_NAME",
    "STUDY_DB_NAME",
    "FamilySupport",
    "GridPoint",
    "StudyError",
    "StudyOutcome",
    "StudySpec",
    "StudyStore",
    "Sweep",
    "apply_sweep",
    "compute_statements",
    "known_keys",
    "load_study",
    "parse_study",
    "read_study_csv",
    "read_study_episodes_csv",
    "run_study",
    "study_columns",
    "summarize_point",
]
