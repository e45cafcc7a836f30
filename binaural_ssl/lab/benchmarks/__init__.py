"""
Benchmark scripts that print figures (not timed tests): ``binaural-ssl benchmark <name>``.

- ``ssl_benchmark``: the biomimetic Localizer against GCC-PHAT, SRP-PHAT and NormMUSIC on
  simulated audio in three conditions (accuracy, errors, front/back confusion, compute cost).
- ``asr_table``: the paper's Table I on our own material (speech recognition).
- ``node_latency``: latency and CPU of the ROS 2 nodes.

Each module exposes ``main(argv: list[str] | None) -> int``.
"""
