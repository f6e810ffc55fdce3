"""Studies over the task: the reproduction API and Section 4, the benchmark and its
backends, the fault sweep, the generated family, rendering, ahead-of-time
compiling and progress bars. Each stands on the task core and the policies;
nothing below imports from here.
"""
