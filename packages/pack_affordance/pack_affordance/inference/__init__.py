"""Inference: dense affordance over a scene (the predictor), the heatmap and its figure (both
free of torch, for processes that only draw), placement scoring of received clouds, box fit and
the scoring defaults. This __init__ imports nothing, so importing the heatmap stays torch-free."""
