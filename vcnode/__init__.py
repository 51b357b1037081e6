"""vcnode: few-shot system identification with variational controlled neural ODEs.

Data flows one way: ``systems`` -> ``data`` -> ``models`` -> ``train``;
``models`` -> ``mpc`` -> ``evaluate``; ``recording`` logs arrays from any of them.
The library never imports ``app`` (the server), FastAPI or viser.
"""

__version__ = "0.1.0"
