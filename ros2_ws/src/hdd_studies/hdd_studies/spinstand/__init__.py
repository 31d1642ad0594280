"""Section 6 on a simulated spin stand: batched engine, measurements, study and report.

Modules: :mod:`~hdd_studies.spinstand.engine` (batched twins of the core objects),
:mod:`~hdd_studies.spinstand.loops` (the two loops, configurations, step-by-step reference runs),
:mod:`~hdd_studies.spinstand.measure` (error rejection, spectra, step averages, margins), the
study: :mod:`~hdd_studies.spinstand.config` (its knobs, the paper's numbers),
:mod:`~hdd_studies.spinstand.plan` (batch lengths, dense bands),
:mod:`~hdd_studies.spinstand.batching` (runs in one engine call),
:mod:`~hdd_studies.spinstand.readings` (a loop under one reading),
:mod:`~hdd_studies.spinstand.merit` (figures of merit),
:mod:`~hdd_studies.spinstand.sensitivity` (the alternative readings),
:mod:`~hdd_studies.spinstand.study` (the study runner; re-exports the study's public names),
:mod:`~hdd_studies.spinstand.progress` (the progress bar); :mod:`~hdd_studies.spinstand.report`
(Markdown report and figures). Pure core: no ROS imports.
"""
