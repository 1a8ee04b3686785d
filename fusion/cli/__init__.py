"""The command line: ``main`` registers the commands by module name (imported only when run); each
command module parses its arguments, calls one library function and prints its result. Only here are
logging handlers configured (``log_setup``).
"""
