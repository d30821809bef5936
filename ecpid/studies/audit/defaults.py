"""An audit's defaults as plain values (no imports), so that every ``ecpid`` command's
parser is built without loading the claims' schema (pydantic: 0.14 s of each start)."""

#: Where `ecpid audit` writes (DIR of DIR/<name>/).
DEFAULT_OUT = "runs/audit"
