"""The aim-training game: a pixel stand-in for the paper's CSGO aim map (its env, data, suite and tables)."""
