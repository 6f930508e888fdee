"""Safety shields that wrap a Gymnasium environment."""
