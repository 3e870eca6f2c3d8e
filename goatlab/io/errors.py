"""The error type for user mistakes (bad files, wrong units, unknown names).

The CLI prints its message as one line and exits non-zero, without a traceback; messages name the
file and the problem.
"""


class GoatlabInputError(ValueError):
    """Bad input from the user: the message is one line that names the file and the problem."""
