"""The two phases of RoMPLA (paper section V) and their composer: open-loop policy learning
(KiPLA, phase 1), closed-loop policy learning (GAL-MPC episodes, phase 2), episodes and their
evaluation, and the pipeline that runs both."""
