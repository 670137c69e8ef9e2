"""The stripe-image simulator: renders a scene seen by a simulated rig into a session."""
