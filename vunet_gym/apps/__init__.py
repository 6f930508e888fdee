"""What a person runs to watch or drive: the demo and keyboard teleop."""
