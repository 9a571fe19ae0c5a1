"""Training skyrelay's bundled detector (dev time only: torch comes from the ``train`` extra).

``network`` (the CenterNet and its export wrapper), ``dataset`` (crops and targets),
``loop`` (losses, optimiser, time budget), ``export`` (ONNX in the ultralytics layout) and
``evaluate`` (AP50, recall; numpy only). Runtime code never imports this package but
``evaluate``; ``skyrelay train-detector`` (``agent/train_detector.py``) drives it.
"""
