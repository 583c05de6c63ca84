"""The single-step claw game of the paper's section 2: env ``claw-v0``, suite ``claw``, its tables and
figures."""
