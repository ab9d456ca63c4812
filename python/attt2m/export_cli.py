"""`attt2m export ...` = `PYTHONPATH=export python -m attt2m_export ...` (the exporter lives in
export/attt2m_export, outside the installed package; see docs/export.md)."""
from __future__ import annotations

import sys
from pathlib import Path

EXPORT_DIR = Path(__file__).resolve().parents[2] / "export"


def main(argv: list[str] | None = None) -> int:
    if not (EXPORT_DIR / "attt2m_export" / "__main__.py").is_file():
        print(f"attt2m export: exporter not found at {EXPORT_DIR}/attt2m_export "
              "(it ships with the repository, not with the installed package)", file=sys.stderr)
        return 2
    if str(EXPORT_DIR) not in sys.path:
        sys.path.insert(0, str(EXPORT_DIR))
    from attt2m_export.__main__ import main as export_main

    return export_main(argv)
