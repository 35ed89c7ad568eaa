"""The contract everything else speaks: bus messages and keys, and the metrics read from them.

It imports nothing of the project, and every other package may import it: the server
publishes these messages, the console, the recorder and a lab's scripts read them.
"""
