"""THETA perception: HSV glove filter, segmentation, classifier.

Live inference (policy, views, bins, hsv, metrics) needs numpy, OpenCV and onnxruntime only; training (models,
losses, train, training_data, export) needs torch.
"""
