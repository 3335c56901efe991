"""Analyses over a trained run: saliency, attention, feature distances, embeddings, retrieval, robustness.

One module per analysis (each runs as ``atloc explain NAME``), over the shared
forward-pass cache (``cache``, ``cache_key``) and the pieces analyses share
(``features``, ``route``, ``nearest``, ``embedding_metrics``, ``annotations``,
``render``). Depends on ``atloc``; never imports ``views`` or ``app``
(docs/design.md §1).
"""
