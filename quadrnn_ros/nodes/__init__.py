"""ROS 2 nodes of quadrnn_ros: thin glue between messages and the ROS-free core."""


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
