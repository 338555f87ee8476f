"""The root of the project's exception tree: ``WmrHilError``.

Every error the project raises derives from it (as python-can's ``CanError``), so a user of the
bench catches all of them with one ``except WmrHilError`` and still gets the specific class
(``TransportError``, ``BringUpError``, ``ScenarioError`` …) and its built-in base (``ValueError``
for bad input, ``RuntimeError`` for a failed run) for finer handling.

It is a package of its own, importing nothing, because the layering forbids the natural homes:
``controller/`` and ``bus/`` import nothing of the project and ``tools/`` may not be imported by
the processes. ``tests/test_layout.py`` lets every package import this one and nothing else.
"""

from __future__ import annotations


class WmrHilError(Exception):
    """Base of every wmr-hil error."""
