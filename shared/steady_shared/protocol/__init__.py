"""The wire protocol: message types, their schema, the msgpack codec and the Zenoh key expressions."""
