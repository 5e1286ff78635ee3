"""``sioc fleet``: estimate a whole collection of recordings on Dask, one machine or a cluster.

- :mod:`~sioc_ros.fleet.inputs`: bags, CSVs, directories and globs as recordings, each
  keyed by path, size and mtime (what a rerun skips);
- :mod:`~sioc_ros.fleet.task`: one recording through ``sioc estimate``'s pipeline
  (:func:`sioc_ros.cli.main.estimate_records`), as one row, never an exception;
- :mod:`~sioc_ros.fleet.table`: the rows as Parquet or CSV, and the journal that keeps the
  finished rows of a killed run;
- :mod:`~sioc_ros.fleet.run`: the Dask job (an embedded ``LocalCluster`` or a scheduler's
  address), pooling (:mod:`sioc_ros.pipeline.pool`) and the summary;
- :mod:`~sioc_ros.fleet.figure`: the weights per recording against the pooled band.

Dask, distributed and pyarrow are the ``fleet`` extra of setup.py; nothing else of
``sioc_ros`` imports them.
"""
