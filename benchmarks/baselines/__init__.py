"""Baselines the benchmarks run beside slicetrack (benchmark code, not part of the package API).

* :mod:`plain_floor`: circle-fit each blob of each slice and link similar circles across frames
  (the "plain floor" of DESIGN.md section 5; our own implementation).
* :mod:`efficient_ransac`: CGAL's Efficient RANSAC (Schnabel et al. 2007) through the ``cgal``
  PyPI package, the tool a user would pick instead.

Import them with the ``benchmarks`` folder on ``sys.path``: ``from baselines.plain_floor import
plain_floor``.
"""
