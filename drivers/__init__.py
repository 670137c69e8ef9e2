"""stripescan: drivers."""
