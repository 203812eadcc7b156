"""lie.commands: the installed command-line tools and what they share.

- ``lietraj-evaluate`` (`lie.commands.evaluate`): APE and RPE of an estimate against a
  reference, associated, offset, aligned, with tables, a figure and a results file.
- ``lietraj-smooth`` (`smoothing.commands`, in the `smoothing` package because it smooths):
  a trajectory file smoothed with a Gaussian window in seconds, saved in its own format.

`lie.commands.arguments` holds what the commands (and the examples) share: the argument
parser whose errors are one line, the number types of the options, trajectory loading by
format, the compilation cache and the markdown tables; `lie.commands.figures` holds the
figure helpers (matplotlib is optional: imported only when a figure is drawn).
"""

from lie.commands import arguments as arguments

__all__ = ["arguments"]
