"""
The closed-loop demo (``binaural-ssl demo``): turn, lock, present an ear, recognize.

``run.run_demo`` starts the nodes, ``monitor.DemoMonitor`` records the topics into a
``timeline.Timeline``, and ``timeline`` turns it into the per-utterance summary and the plot.
"""
