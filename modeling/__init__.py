"""stripescan: modeling."""
