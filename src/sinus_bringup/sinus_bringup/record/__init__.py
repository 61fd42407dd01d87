"""Recording and replay: the recorder node, rosbag2 MCAP bags (`bag_io`), the player."""
