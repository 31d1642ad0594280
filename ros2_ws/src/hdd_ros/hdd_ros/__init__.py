"""rclpy glue of the servo graph's nodes: QoS, takes with the publisher's GID, the input
waiter, parameter declaration and the node lifecycle (``docs/design.md``)."""
