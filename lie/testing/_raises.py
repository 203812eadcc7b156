"""`raises_check_error`: a context manager for `CheckError`, eager or from a compiled program."""

from __future__ import annotations

import contextlib
import dataclasses
import re
from collections.abc import Iterator

import jax

from .. import checks

__all__ = ["CheckErrorInfo", "raises_check_error"]

_MARK = "CheckError: "


@dataclasses.dataclass
class CheckErrorInfo:
    """What `raises_check_error` caught, filled in when its block ends.

    Attributes:
        message: the `CheckError`'s text (also when it came through a runtime error).
        error: the exception caught: a `lie.checks.CheckError`, or the
            `jax.errors.JaxRuntimeError` that carried one out of a compiled program.
    """

    message: str = ""
    error: BaseException | None = None


def _carried_message(error: BaseException) -> str | None:
    """The CheckError text inside a runtime error's message, or None if it has none."""
    text = str(error)
    at = text.rfind(_MARK)
    if at < 0:
        return None
    return text[at + len(_MARK) :].strip()


@contextlib.contextmanager
def raises_check_error(match: str | None = None) -> Iterator[CheckErrorInfo]:
    """Context manager: the block must raise a `lie.checks.CheckError`.

    On concrete input a failing check raises `CheckError` directly. Inside a compiled
    program (`jit`) it is raised on the host by a callback and reaches the caller as a
    `jax.errors.JaxRuntimeError` ("INTERNAL: CpuCallback error ...") whose message ends with
    the CheckError's text, which ``pytest.raises(CheckError)`` does not catch. This accepts
    both. JAX dispatches asynchronously, so the error of a compiled call appears when its
    result is computed or blocked on: keep ``.block_until_ready()`` (or the use of the
    result) inside the block.

    Any other exception (also a runtime error without a CheckError in it) passes through
    unchanged.

    Arguments:
        match: a regular expression that the CheckError's text must contain
            (``re.search``, as in ``pytest.raises``), or None.

    Yields:
        A `CheckErrorInfo`, whose `message` and `error` are set when the block ends.

    Raises:
        AssertionError: nothing was raised (the message says whether validation was on),
            or the text does not match `match`.
    """
    info = CheckErrorInfo()
    try:
        yield info
    except checks.CheckError as e:
        info.message, info.error = str(e), e
    except jax.errors.JaxRuntimeError as e:
        message = _carried_message(e)
        if message is None:
            raise
        info.message, info.error = message, e
    else:
        hint = (
            ""
            if checks.is_enabled()
            else " (validation is off where the block ends: is it on where the check runs? "
            "lie.checks.validation())"
        )
        raise AssertionError(f"no CheckError was raised{hint}")
    if match is not None and not re.search(match, info.message):
        raise AssertionError(
            f"the CheckError's text does not match {match!r}: {info.message!r}"
        ) from info.error
