"""Fitting the twin to a particular joint: replay recorded duties, fit parameters to the angle.

``logs`` reads and checks a run's CSV, ``replay`` runs the recorded duties open loop through
many parameter variants at once (one batched MuJoCo model, chunks over processes), ``fit``
is the bounded least-squares fit with its Jacobian statistics, ``targets`` fits the paper's
reported numbers instead of a log, ``report`` writes fitted.toml, identify.json and the figure.
"""
