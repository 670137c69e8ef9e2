"""stripescan: the workflows users run — scanning, calibrating, replaying, modelling."""
