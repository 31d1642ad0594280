"""Section 6 on a simulated spin stand: batched engine, measurements, study and report.

Modules: :mod:`~hdd_studies.spinstand.engine` (batched twins of the core objects),
:mod:`~hdd_studies.spinstand.loops` (the two loops, configurations, step-by-step reference runs),
:mod:`~hdd_studies.spinstand.measure` (error rejection, spectra, step averages, margins),
:mod:`~hdd_studies.spinstand.study` (the study runner) and :mod:`~hdd_studies.spinstand.report`
(Markdown report and figures). Pure core: no ROS imports.
"""
