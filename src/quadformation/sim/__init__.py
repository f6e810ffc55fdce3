"""The plant: the paper's dynamics, the disturbances, the batched world, the links.

``dynamics`` holds (2)–(3) and their integrators, ``disturbances`` the models
that lower to the kernel's array forms, ``world`` the batched state and its
compiled step, ``comms`` what each receiver holds under ``[comms]`` faults.
Nothing here knows the task's reward or any RL library.
"""
