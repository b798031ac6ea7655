"""The RLPD learner (`rlpd.RLPDLearner`), its buffers (`buffer`) and the Gymnasium trainer (`gym_train`): what
ikostrikov/rlpd's `agents/` and `data/` hold. Layer 6: may import hand, tasks, sim, teleop, data, rewards and
reset; never the loop or the CLI (docs/interfaces.md, "Layers")."""
