"""Building the environment a robot (or simulator) runs, with its named wrappers."""
