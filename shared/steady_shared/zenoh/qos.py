"""How commands travel: ahead of the data in every Zenoh queue they share.

Transitions, acknowledgements and weights go at Zenoh's default priority (DATA). A command goes at
INTERACTIVE_HIGH, an e-stop at REAL_TIME, both `express` (sent at once, not held to be batched with
other messages) and BLOCK (never dropped): a router or a link that is busy with a fleet's data takes
the command first. Every publisher of commands (the api, the learner) puts them with these options.
"""

from __future__ import annotations

from typing import Any

import zenoh


def command_qos(command: str) -> dict[str, Any]:
    """The Zenoh put options of a command named `command` (keyword arguments of `put`)."""
    return {
        "congestion_control": zenoh.CongestionControl.BLOCK,
        "priority": zenoh.Priority.REAL_TIME if command == "estop" else zenoh.Priority.INTERACTIVE_HIGH,
        "express": True,
    }
