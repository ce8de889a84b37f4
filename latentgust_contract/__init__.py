"""The contract both FMUs and the master share (issue 28): defined once, carried with the data.

* :mod:`.signals` — the one table of FMI signals (name, type, causality, variability, unit,
  description, default, range, and where each estimator parameter comes from: case field,
  settings field, filter argument, command-line flag);
* :mod:`.card` — the model card as loaded and validated once (:class:`~.card.Card`) and the card
  summary that crosses FMI (:class:`~.card.CardSummary`, with the crop nodes, sensors, body outline);
* :mod:`.settings` — :class:`~.settings.EstimatorSettings`; :mod:`.case` — the case spec
  :class:`~.case.CosimCase` and the flags; :mod:`.geometry` — the slice-column rule and the
  solver's default body; :mod:`.fmu` — the FMU base (state table, guard, registration);
  :mod:`.files` — the files an FMU writes for its host (checked before any work, written atomically).

Standard library only (but :mod:`.fmu`, which imports pythonfmu); imports nothing of the project;
staged into each FMU by ``orchestration/fmubuild/build.py``.
"""
