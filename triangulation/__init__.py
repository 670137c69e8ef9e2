"""stripescan: triangulation."""
