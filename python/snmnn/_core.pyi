"""Type stubs of the compiled core, snmnn._core."""

__version__: str

class TrainingError(RuntimeError): ...
