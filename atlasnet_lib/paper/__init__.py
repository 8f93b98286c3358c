"""The paper's reproduction, beside the library and built on it (the library never imports it).

- :mod:`.reproduce`  the laptop-scale analogues of Tables 1-3 and the FAUST table, the paper's claims checked
- :mod:`.figures`    the paper's printed figures (a leaf module)
- :mod:`.results`, :mod:`.kept`  the notebooks' expensive results, kept in ``results/`` keyed by what they depend on
- :mod:`.correspondence_benchmark`  notebook 05's benchmark on the anny bodies
- :mod:`.distortion_study`  notebook 06's study of the atlas's distortion over the test set
- :mod:`.theory`, :mod:`.fitting`  notebook 00: Proposition 1 measured; patches fitted directly to one shape
- :mod:`.notebook`   the notebooks' tooling: quick / retrain modes, the shipped networks, the main job, the prose
  check, the timings tables, the demo
- :mod:`.cli`        ``python -m atlasnet_lib.paper reproduce | results | notebooks | demo``
"""
