"""The RBF add-on against baselines of the same low-frequency gain (docs/baselines.md).

Modules: :mod:`~hdd_studies.baselines.config`, :mod:`~hdd_studies.baselines.linearised`,
:mod:`~hdd_studies.baselines.entries`, :mod:`~hdd_studies.baselines.runs`,
:mod:`~hdd_studies.baselines.rows`, :mod:`~hdd_studies.baselines.study` (the runner; re-exports
the public names) and :mod:`~hdd_studies.baselines.report`.
"""
