"""The kitchen's tasks and sizes (no MuJoCo import)."""

TASKS = ("microwave", "kettle", "bottom burner", "top burner", "light switch", "slide cabinet",
         "hinge cabinet")
EPISODE_STEPS = 280
#: the tasks a demonstration completes in order (its task sequence)
N_SEQ = 4
STATE_DIM = 30
ACTION_DIM = 9
