"""Shared pytest configuration: JAX on the CPU, float64 only where sagjax scopes it."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
