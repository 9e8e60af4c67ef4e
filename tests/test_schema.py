"""The results schema page (canopyrt/results/schema.md) is what the code writes. Reference: the
page regenerated now from a run with one sensor of every kind; any variable, dimension, unit or
meaning that changed without the page being regenerated (python -m canopyrt.results.schema >
canopyrt/results/schema.md) fails here."""

import os

from canopyrt.results.schema import schema_markdown

PAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "canopyrt", "results", "schema.md")


def test_the_schema_page_matches_the_code():
    with open(PAGE, encoding="utf-8") as fh:
        page = fh.read()
    now = schema_markdown()
    if page != now:
        old, new = set(page.splitlines()), set(now.splitlines())
        raise AssertionError("canopyrt/results/schema.md is out of date; regenerate it with "
                             "python -m canopyrt.results.schema > canopyrt/results/schema.md\n"
                             f"only in the page: {sorted(old - new)[:5]}\nonly in the code: {sorted(new - old)[:5]}")
