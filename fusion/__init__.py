"""The application: estimator, servo, sessions, logs, drivers and the CLI."""
