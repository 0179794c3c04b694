"""Human intervention: a source that may command the robot instead of the policy, step by step.

The control loop asks its source once per training step, after the policy chose its action; a source
answers at once (it never blocks the loop) with an action in env units, or None to let the policy
act. `source.py` defines the seam and `--intervene`'s specs, `terminal.py` a source typed at the
terminal, `scripted.py` one backed by any Python function (tests, simulations, a teleop driver),
`experts.py` scripted controllers for the simulated tasks.
"""
