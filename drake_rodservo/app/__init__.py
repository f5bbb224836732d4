"""The user-facing layer: the ``rodservo`` CLI, the experiments, plots and reports."""
