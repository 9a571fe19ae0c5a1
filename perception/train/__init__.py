"""Training skyrelay's bundled detector (dev time only: torch comes from the ``train`` extra).

``network`` (the CenterNet and its export wrapper), ``dataset`` (samples, crops and targets),
``loop`` (losses, optimiser, time budget), ``export`` (ONNX in the ultralytics layout),
``calibrate`` (the model's GSD and score power on held-out frames) and ``evaluate`` (AP50,
recall). Only ``network``, ``loop`` and ``export`` need torch; runtime code never imports
this package, tests and benchmarks read ``dataset`` and ``evaluate``; ``skyrelay
train-detector`` (``sim_fleet/render/train_detector.py``) drives it.
"""
