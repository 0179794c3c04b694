"""What arrives from the actors, on the inbox thread: decode, bounds, sequence accounting, acknowledgements,
the write-ahead log, spill and the hand-over to the main thread."""
