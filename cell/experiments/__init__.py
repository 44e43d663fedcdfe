"""Experiments behind `cell experiment ...`: seeded runs that write JSON, CSV and PNG."""
