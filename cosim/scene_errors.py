"""One-line messages for bad scene input: the formatter of :mod:`cosim.options`, under its former name.

The scene schema (:mod:`cosim.scene`) and every backend's options use the same functions; see
:mod:`cosim.options` for what a message contains.
"""

from cosim.options import (  # noqa: F401  (re-exported)
    MAX_MESSAGE,
    closest,
    format_error_entry,
    format_validation_error,
    non_finite_key,
    one_line,
    refuse_coercion,
    show_value,
    unknown_key_message,
)
