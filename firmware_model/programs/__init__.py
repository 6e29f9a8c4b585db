"""Controller programs written in the fixed-point DSL (``firmware_model.fixed``).

One module per controller, mirroring the float reference (``firmware_model.reference``) block
by block: ``pid``, ``smc`` and ``ftc``. ``process_image`` is the PLC interface they share;
``controller`` runs a program behind the common controller interface (``ftc-fixed`` ...).
"""
