"""The YAML configs, installed as package data: rigs, objects, scenarios, the estimator, session profiles."""
