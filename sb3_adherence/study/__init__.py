"""A person in the loop: a browser study server, its logs, and the fit of a person's compliance.

- :mod:`.spec`: the study file (YAML), checked key by key;
- :mod:`.server`: the ASGI app (``python -m sb3_adherence.study serve``);
- :mod:`.logs`: one JSON-lines file per session, read back as flat tables;
- :mod:`.fit`: the person's own policy, their compliance (constant and contextual) with bootstrap CIs, the
  likelihood-ratio test, and the fit as a simulated human;
- :mod:`.export`: the logs as an :class:`~sb3_adherence.OfflineDataset` (the drives without advice) and as a
  Minari dataset (every block);
- :mod:`.scripted`: a scripted participant played in-process through the server's session code (no browser).
"""
