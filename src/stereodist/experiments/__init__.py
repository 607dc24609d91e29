"""The seed's experiments, reproduced end to end on the simulator (``seed``)."""
