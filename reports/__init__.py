"""Figures and reports built on ``avo_verify`` results (imported lazily by the CLI)."""
