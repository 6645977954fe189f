"""Robot descriptions shipped with drake_fdi (installed as ``drake_fdi.models``)."""
