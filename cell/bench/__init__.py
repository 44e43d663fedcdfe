"""Benchmarks behind `cell bench ...`: they print figures as JSON; no timing lives in tests."""
