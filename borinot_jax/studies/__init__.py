"""Design studies: sweeps and gradient-based design optimisation through the solver.

    spec = load_study("tail_end_mass")            # bundled name or a path; validated, no JAX
    summary = run_study(spec, Path("out/"))       # batched designs, results.jsonl, resumable

A study names design parameters (physical quantities of the robot with bounds and units,
:mod:`.design`), one or more missions, metrics of the optimum (:mod:`.metrics`, each with its
gradient by the implicit adjoint), and what to do: a sweep, an optimisation, gradient checks
(:mod:`.schema`). ``borinot study FILE`` runs one from the command line.
"""

from __future__ import annotations

from .._lazy import lazy_exports
from .schema import STUDY_LIBRARY, StudySpec, load_study, load_study_file

__all__ = ["STUDY_LIBRARY", "StudySpec", "load_study", "load_study_file", "run_study"]

__getattr__, __dir__ = lazy_exports(__name__, {"run_study": "run"})
