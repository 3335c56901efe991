"""Analyses over a trained run: saliency, attention, feature distances, embeddings, viewers.

Depends on ``atloc``; never imports ``app``.
"""
