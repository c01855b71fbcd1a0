"""`python -m fdrender.io.formats` prints the registered formats as docs/formats.md lists them."""

from fdrender.io.formats import table

print(table(), end="")
