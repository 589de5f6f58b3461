"""The RAM budget of stock LINX on a Nano: the listener's buffers, allocated anew at every listener start and never freed.

`LinxSerialListener::Start()` (LINX's core/listener/LinxSerialListener.cpp) mallocs its receive
and send buffers, 64 bytes each on a Nano, every time the listener starts, and `Close()` frees
neither. The listener starts at power-on and again after every disconnect (0x0011); a jump to
address 0 (an unregistered custom command) restarts the whole sketch, whose C runtime clears
the heap. avr-libc's malloc keeps `__malloc_margin` (128 bytes) between the heap and the stack
and puts a 2-byte size in front of each block, so each start costs 132 bytes of what lies
between the end of the static data and the stack.

The stock image's static RAM is estimated from the classes the sketch instantiates (their
layout is in the LINX sources; avr-gcc keeps string literals and vtables in RAM): Serial's
two 64-byte rings and state (157 bytes), the listener object with its custom-command table
(about 300), the Nano device object with its Wi-Fi fields (about 160), its channel, speed and
servo tables (about 170), the vtables of the device and listener classes (about 450), debug
strings and the core's timers (about 60): about 1,300 bytes. With about 60 bytes of stack below
`Start()` that leaves 560 bytes of heap, room for four starts: the one at power-on and three
restarts, so the fourth session's disconnect on a board that is not reset in between leaves
the listener without buffers (malloc returns NULL and the listener reads into address 0): the
board answers nothing until it is reset, as four sessions in a row were seen to do.
`ListenerHeap(heap_bytes)` takes another budget for a board whose image differs.
"""

from __future__ import annotations

NANO_SRAM_BYTES = 2048
STOCK_STATIC_RAM_BYTES = 1300       # estimate, see the module docstring
STACK_AT_LISTENER_START_BYTES = 60
MALLOC_MARGIN_BYTES = 128           # avr-libc's __malloc_margin
MALLOC_HEADER_BYTES = 2             # avr-libc stores each block's size in front of it
LISTENER_BUFFER_BYTES = 64          # the Nano's ListenerBufferSize; two are allocated per start
STOCK_HEAP_BYTES = NANO_SRAM_BYTES - STOCK_STATIC_RAM_BYTES - STACK_AT_LISTENER_START_BYTES - MALLOC_MARGIN_BYTES
START_COST_BYTES = 2 * (LISTENER_BUFFER_BYTES + MALLOC_HEADER_BYTES)


class ListenerHeap:
    """The stock listener's heap: start() allocates one start's buffers or reports that it
    cannot; reset() is a power-on or a restart of the sketch."""

    def __init__(self, heap_bytes: int = STOCK_HEAP_BYTES):
        if heap_bytes < START_COST_BYTES:
            raise ValueError(f"a stock listener needs {START_COST_BYTES} bytes of heap to start at all, "
                             f"got {heap_bytes}")
        self.heap_bytes = heap_bytes
        self.reset()

    def reset(self) -> None:
        self.used = 0
        self.starts = 0

    @property
    def starts_that_fit(self) -> int:
        """Listener starts (power-on included) before one finds no RAM."""
        return self.heap_bytes // START_COST_BYTES

    def start(self) -> bool:
        """One listener start: True if its two buffers were allocated, False if malloc failed."""
        if self.used + START_COST_BYTES > self.heap_bytes:
            return False
        self.used += START_COST_BYTES
        self.starts += 1
        return True
