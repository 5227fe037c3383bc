"""Where a Q indexed by the executed action has a structural edge: a new driver, and drives recorded without help.

AdherenceDQN's ``Q(x, executed action)`` does not depend on the driver's compliance (theta enters only the target
and the recommendation rule); a regular DQN's ``Q(x, recommendation)`` has it built in. Two benchmarks test what
that buys, on LaneChange-v0 with the tuned zoo files, on the shared runner (``benchmarks.runner``: its cache, resume
and executors, and its statistics, rliable: IQM, stratified-bootstrap CIs across training seeds):

- **Transfer.** AdherenceDQN and SB3's DQN train at theta 0.5 (that run is also their from-scratch run at 0.5),
  then meet drivers with theta 0.2 and 0.8. Zero-shot: the models as they are. Fine-tuning: ``load`` the
  pretrained model on the new driver, ``load_replay_buffer`` (its data stay: a deployed recommender keeps what it
  has seen), AdherenceDQN also ``reset_compliance_estimate()`` (it re-estimates theta from its prior), then
  ``learn(..., reset_num_timesteps=False)`` (the exploration schedule goes on where it ended). Against training
  from scratch on the new driver: the steps each method's fine-tuning curve needs to reach the from-scratch final
  IQM return. Files ``transfer_runs.csv``.
- **Offline.** Drives of the driver alone (``record_driver_drives``: no recommendation ever followed, as many
  transitions as the online budget) train AdherenceDQN with ``learn_offline`` at the compliance the recommender
  will face, with no env interaction; a regular DQN learns nothing about recommendations from them. The
  extrapolation problem is measured as the share of recommendations the driver itself makes with probability
  below 1 % (the data hardly show their outcome there); the conservative (CQL) weight is chosen on validation
  episodes among a few. Then online fine-tuning from the offline start against AdherenceDQN from scratch. Files
  ``offline_runs.csv``.

    python -m benchmarks.structural_edge --output            # both, reports committed (~1 h on 2 cores)
    python -m benchmarks.structural_edge --preset tiny --results-dir /tmp/edge   # every stage, for the tests

Training seeds 300+ and test episodes at seeds 5_000_000+ were used by nothing before this benchmark. Modules: the
kinds of run (:mod:`~benchmarks.structural_edge.stages`), the presets and their runs
(:mod:`~benchmarks.structural_edge.presets`), the tables and report (:mod:`~benchmarks.structural_edge.report`), the
command line (``__main__``).
"""
