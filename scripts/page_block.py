"""Replaces a generated block of a Markdown page, atomically.

The block runs from its BEGIN marker to its END marker, both included in
`block`; the rest of the page is kept. A page without the markers (or no
page) becomes `new_page_head` followed by the block. The page is written to
a temporary file, fsynced and renamed over the old one: a reader sees the
old page or the new one, never half of either.
"""
import os


def replace_block(path, begin, end, block, new_page_head=""):
    page = open(path).read() if os.path.exists(path) else ""
    if begin in page and end in page:
        head, rest = page.split(begin, 1)
        page = head + block + rest.split(end, 1)[1]
    else:
        page = new_page_head + block + "\n"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(page)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
