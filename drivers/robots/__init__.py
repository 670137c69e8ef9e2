"""stripescan: robots: the interface that moves the flange, the JSON-lines protocol over TCP, and
the pose stream that follows a live robot."""
