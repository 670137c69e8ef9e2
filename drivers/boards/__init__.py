"""stripescan: laser boards: the interface, the serial-line base and one module per dialect."""
