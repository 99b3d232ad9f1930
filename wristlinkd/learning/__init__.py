"""Learning: training, evaluation, the generated gesture set; offline.

Pure like the runtime core (numpy, no I/O): recordings come in as values,
models leave as bytes. The commands ``train``, ``evaluate``, ``stats`` and
``record`` and the benches use it; the data sets' readers are in
:mod:`wristlinkd.datasets`.
"""
