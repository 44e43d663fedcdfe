"""Benchmark implementations behind ``cell bench ...``: protocols, peers, JSON figures."""
