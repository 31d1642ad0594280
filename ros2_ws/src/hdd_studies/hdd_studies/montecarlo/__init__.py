"""The Monte Carlo robustness study (``scripts/montecarlo.py``, docs/robustness.md): drives
within tolerances of the plant parameters, every compensator on every drive.

Modules: :mod:`~hdd_studies.montecarlo.tolerance` (the spreads and their spec),
:mod:`~hdd_studies.montecarlo.drives` (drawing drive i from its own seed),
:mod:`~hdd_studies.montecarlo.runs` (the configuration and the task of one chunk),
:mod:`~hdd_studies.montecarlo.study` (the run and its statistics),
:mod:`~hdd_studies.montecarlo.plots` (box plots) and :mod:`~hdd_studies.montecarlo.cli`.
"""
