"""Offline code generators (sympy).  Not imported by the runtime core.

* :mod:`.generate_elastic` writes ``robot_hinf_control/control/elastic_generated.py`` (Theorem 2,
  control-law.md §2.4).  Regenerate with
  ``python -m robot_hinf_control.codegen.generate_elastic``.
"""
