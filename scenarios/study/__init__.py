"""Robustness studies: the study file, its execution (in-process or Dask), its report.

* :mod:`~scenarios.study.spec` (a study as data, the factors),
  :mod:`~scenarios.study.spec_file` (reading and validating a study file),
  :mod:`~scenarios.study.probe` (its extreme levels built as runs at load) and
  :mod:`~scenarios.study.identity` (the study hash: values, resolved base, code version);
* :mod:`~scenarios.study.problem` (one run's points, depth errors and start pose),
  :mod:`~scenarios.study.chunk` (the rows of a chunk), :mod:`~scenarios.study.dataset` (the
  Parquet parts, the manifest, their verification, ``read_dataset``),
  :mod:`~scenarios.study.execute` (the chunks on Dask) and :mod:`~scenarios.study.cli`
  (``scenarios/study.py``);
* :mod:`~scenarios.study.stats` (a data set's numbers), :mod:`~scenarios.study.figures`,
  :mod:`~scenarios.study.tables` (Markdown) and :mod:`~scenarios.study.report`
  (``scenarios/study_report.py``).
"""
