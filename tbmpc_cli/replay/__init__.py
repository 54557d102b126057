"""Replay validation of a flight against a controller: disturbance containment (W_k^m ∈ W),
tube containment (X_k − X̄_k ∈ Z), constraint satisfaction (X_k ∈ X, U_k ∈ U), the paper's
figures and what replay.json holds (:mod:`.data`); the report is :mod:`tbmpc_cli.report`."""
