"""The mismatch diagnosis: replay the input through the nominal model, study
the residual, fit candidate physics from :mod:`jitterloop.plant.effects`, choose on
held-out data, explain, plot.

Imports :mod:`plant` only (never ``services`` or Zenoh).
"""

from jitterloop.analysis.diagnose.core import DEFAULT_CANDIDATES, MAX_FIT, diagnose
from jitterloop.analysis.diagnose.data import DataError, Dataset, NominalModel, dataset_from_arrays, load_csv, load_data, load_model
from jitterloop.analysis.diagnose.result import JSON_KEYS, CandidateResult, Diagnosis, Evidence
from jitterloop.analysis.diagnose.simulation import fit_percent

__all__ = [
    "diagnose", "DEFAULT_CANDIDATES", "MAX_FIT",
    "DataError", "Dataset", "NominalModel", "dataset_from_arrays", "load_csv", "load_data", "load_model",
    "Diagnosis", "CandidateResult", "Evidence", "JSON_KEYS", "fit_percent",
]
