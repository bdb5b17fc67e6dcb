"""Command-line tools around the Estimator: lift, convert-calib, export, bench,
detect2d, setup-weights."""
