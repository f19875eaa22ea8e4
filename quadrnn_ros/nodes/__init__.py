"""ROS 2 nodes of quadrnn_ros: thin glue between messages and the ROS-free core."""


def parameter_descriptor(name, default, description, value_range, read_only):
    """Return the ParameterDescriptor of one entry of a node's parameter table.

    ``value_range`` (min, max) becomes an integer range (step 1) for int defaults or a
    floating-point range for float defaults; bools and lists get none (list entries are
    checked by the node's on-set callback).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if value_range is not None and not isinstance(default, (bool, list)):
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=value_range[0],
                                                     to_value=value_range[1], step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(value_range[0]), to_value=float(value_range[1]), step=0.0)]
    return descriptor


def run_node(node_class, name, argv=None):
    """Init rclpy, spin one ``node_class()`` until shutdown, clean up; return the exit status.

    The shape of ros2/demos' talker: Ctrl-C or an external shutdown end it quietly (0); a
    node that refuses its parameters (ValueError, rclpy ParameterException) logs the reason
    under ``name`` and returns 2 instead of a traceback.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=argv)
    node = None
    try:
        node = node_class()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:
        rclpy.logging.get_logger(name).error(str(error))
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
