"""Controllers and observers of the paper: simulator-free systems with explicit state."""
