"""Package data: the MJCF model (``puma560.xml``) and the shipped RL policies (``policies/``)."""
