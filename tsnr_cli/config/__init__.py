"""Experiment configuration: schemas, loading, whole-scenario checks."""
