"""Seconds from a page opening on a running explorer to its first readout shown (headless Chromium).

Run:  python scripts/first_readout.py URL [--pages 3]

Opens ``--pages`` pages one after the other (each a new browser context: nothing cached
between them), each timed from ``page.goto`` to the readout's "certified interval" row
visible, and prints each time and their median. Needs playwright and a ``chromium`` binary;
``scripts/wheel_smoke.sh`` runs it on the fresh install's explorer when
``SMAP_SMOKE_BROWSER_PYTHON`` names a Python that has playwright.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import time


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url")
    p.add_argument("--pages", type=int, default=3)
    args = p.parse_args()
    chromium = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
    if chromium is None:
        print("first_readout: no chromium binary", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    shown = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True)
        for _ in range(args.pages):
            page = browser.new_page(viewport={"width": 1280, "height": 760})
            t0 = time.perf_counter()
            page.goto(args.url, wait_until="commit")
            page.get_by_text("certified interval").first.wait_for(timeout=180_000)
            shown.append(time.perf_counter() - t0)
            page.close()
        browser.close()
    print(f"{statistics.median(shown):.2f} s median of {len(shown)} pages ({', '.join(f'{s:.2f}' for s in shown)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
