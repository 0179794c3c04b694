"""The robot's side of the network: the Zenoh link, the outbox, the spool and the acknowledged, resent
delivery of batches."""
