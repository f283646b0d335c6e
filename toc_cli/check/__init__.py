"""Independent checks of a control: the replay on the original dynamics and the necessary conditions."""
