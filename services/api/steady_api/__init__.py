"""Steady's control plane. Only the package exists so far; the service is issue 4's work."""
