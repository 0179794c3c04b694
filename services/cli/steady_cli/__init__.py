"""`steady`: a command-line client of Steady's control plane, over its REST api (httpx, no torch)."""
