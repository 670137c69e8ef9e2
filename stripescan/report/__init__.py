"""stripescan: what a replay writes for people to read: its report and pictures."""
