"""The didactic CFG grid world of the paper's appendix: env ``gridworld-v0``, suite ``gridworld-cfg``, its
table."""
