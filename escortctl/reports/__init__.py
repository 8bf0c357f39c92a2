"""Presentation: the run summary, check reports (text, JSON, JUnit), baselines, plots,
comparisons and animations."""
