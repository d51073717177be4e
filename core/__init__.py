"""What every layer shares: the error type, the YAML-mapping reader, the data model and constants.

``vimu.core`` imports nothing else of vimu; ``vimu.fusion``, ``vimu.datasets``, ``vimu.vio`` and
``vimu.eval`` build on it.
"""
