"""DAgger recovery data (paper Sec. III-C, robot-domain refinement; Appendix A, Anchored Delta-Cmd DAgger): a policy
drives the simulated robot, a failure detector watches the task status, an operator takes over through the
robot's takeover path (pre-alignment, then paper eq. (20)), recovers and finishes the task, and releases; the
episode is recorded with ``intervention`` True on the engaged steps.

- ``detector``: ``FailureDetector`` / ``DetectorConfig`` (stalled, dropped, timeout), pure logic;
- ``scene``: the detector's sample and the physics state of a simulated robot (``capture`` / ``restore``);
- ``recovery``: ``plan_recovery``, the scripted expert from the current state, tried in a shadow simulator;
- ``operator``: the synthetic operator replaying a recovery plan through ``services.teleop``'s session;
- ``policies``: what may drive (Policy, PolicyModel, checkpoint, callable) and two bad policies (hold, drift);
- ``lockstep``: ``collect_dagger(policy, task, seeds, store, config)``, everything in one process, tick by tick;
- ``loop``: the same over the real loop (router, robot_sim, inference, teleop as OS processes; ``procs``),
  with ``sim_service`` (robot_sim whose status carries the scene) and ``policy_service`` (a bad policy served);
- ``config`` / ``ledger``: ``DaggerConfig``; the seeds a store has seen (resume) and the run summary;
- ``__main__``: ``python -m training.dagger --checkpoint PATH --task open_box --episodes N --out STORE``.
"""
