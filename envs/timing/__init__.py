"""The timing suite: how long each method trains and samples on this device, beside the paper's times."""
