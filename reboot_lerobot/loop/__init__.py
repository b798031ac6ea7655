"""REBOOT's autonomous loop (the paper's Algorithm 1): config, episode, in-hand actor, reset and reward
sources, checkpoints, the gRPC actor/learner and the experiment harness. Layer 7: may import every lower
layer; only the CLI and scripts import it (docs/interfaces.md, "Layers")."""
