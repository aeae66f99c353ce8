"""The one way the rig's HTML reports are built: a page with the shared style, and tables."""

from __future__ import annotations

import html

STYLE = ('body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:'
         'collapse;margin:8px 0}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}'
         'img{max-width:100%}.warning{color:#a00}')


def cell_text(value) -> str:
    """A table cell's text.

    Parameters
    ----------
    value : object
        The cell's value.

    Returns
    -------
    str
        '-' for None, 5 significant digits for a float, else ``str(value)``.
    """
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.5g}'
    return str(value)


def table(rows, columns, headers=None, text=cell_text) -> str:
    """An HTML table of ``rows`` (mappings), one column per key of ``columns``.

    Parameters
    ----------
    rows : iterable of mapping
        One mapping per row; a missing key is an empty cell (None).
    columns : sequence of str
        The keys shown, in order.
    headers : sequence of str, optional
        The column headings (default: the keys).
    text : callable, optional
        Cell value -> text (escaped here); default ``cell_text``.

    Returns
    -------
    str
        ``<table>...</table>``.
    """
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in (headers or columns))
    body = ''.join('<tr>' + ''.join(f'<td>{html.escape(text(row.get(c)))}</td>'
                                    for c in columns) + '</tr>' for row in rows)
    return f'<table><tr>{head}</tr>{body}</table>'


def page(title: str, parts) -> str:
    """A whole HTML document with the shared style.

    Parameters
    ----------
    title : str
        The page title (escaped here).
    parts : iterable of str
        The body, as HTML, joined as they are.

    Returns
    -------
    str
        The document, ending with a newline.
    """
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}'
            f'</title><style>{STYLE}</style></head><body>' + ''.join(parts)
            + '</body></html>\n')
