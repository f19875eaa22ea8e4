"""Run a quadrnn_ros command: ``python -m quadrnn_ros <command> [args...]``.

Each command is the ``main`` of one of the package's console scripts (see setup.py), imported
only when that command is asked for, so ``--help`` needs neither rclpy nor numpy.
"""

import importlib
import sys

# command -> 'module:function'; the same targets as the console_scripts in setup.py.
COMMANDS = {
    'controller': 'quadrnn_ros.nodes:controller_main',
    'sim': 'quadrnn_ros.nodes:sim_main',
    'trajectory': 'quadrnn_ros.nodes:trajectory_main',
    'bridge': 'quadrnn_ros.nodes:bridge_main',
    'sil': 'quadrnn_ros.tools.sil:main',
    'evaluate': 'quadrnn_ros.tools.evaluate:main',
    'campaign': 'quadrnn_ros.tools.campaign:main',
    'bench': 'quadrnn_ros.tools.bench:main',
    'robustness': 'quadrnn_ros.tools.robustness:main',
    'preflight': 'quadrnn_ros.tools.preflight:main',
    'identify': 'quadrnn_ros.tools.identify:main',
}


def usage():
    """Return the usage text, which lists every command."""
    lines = ['usage: python -m quadrnn_ros <command> [args...]', '', 'commands:']
    lines += ['  {:<12}{}'.format(name, target) for name, target in COMMANDS.items()]
    lines += ['', 'Run "python -m quadrnn_ros <command> --help" for the options of a command.']
    return '\n'.join(lines)


def load(command):
    """Import and return the main function of a command."""
    module_name, function_name = COMMANDS[command].split(':')
    return getattr(importlib.import_module(module_name), function_name)


def main(argv=None):
    """Dispatch to the command named by the first argument; return the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args and args[0] in ('-h', '--help'):
        print(usage())
        return 0
    if not args or args[0] not in COMMANDS:
        if args:
            print('quadrnn_ros: unknown command {!r}'.format(args[0]), file=sys.stderr)
        print(usage(), file=sys.stderr)
        return 2
    command, rest = args[0], args[1:]
    try:
        command_main = load(command)
    except ModuleNotFoundError as error:
        # Only the command's own module (or its package) missing means "not available"; a
        # module that this one imports being missing is a real failure and keeps its traceback.
        module_name = COMMANDS[command].split(':')[0]
        if not (module_name + '.').startswith(str(error.name) + '.'):
            raise
        print('quadrnn_ros: command {!r} is not available: {}'.format(command, error),
              file=sys.stderr)
        return 1
    # The command sees the same sys.argv shape as when run as a console script.
    sys.argv = ['quadrnn_ros ' + command] + rest
    return command_main()


if __name__ == '__main__':
    sys.exit(main())
