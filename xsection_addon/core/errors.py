"""User-facing errors.

Every problem a user can cause (bad file, bad parameter, empty slab, ...) is
raised as :class:`XSectionError` with a one-line message that names the
problem.  The CLI prints it as ``error: <message>`` and exits non-zero; the
Blender operators report it.  Anything else is a bug and keeps its traceback.
"""


class XSectionError(Exception):
    """A problem with the input or the parameters, explained in one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
