"""Zenoh sessions and the router, TLS/login/access-control configuration, and the deployment's
certificates."""
