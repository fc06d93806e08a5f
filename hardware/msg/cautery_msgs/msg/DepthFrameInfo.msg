# Project message of the electrocautery runtime (package cautery_msgs, ROS 2 .msg syntax, CDR on the wire).
# Log-only: what a depth frame carries beyond sensor_msgs/Image and CameraInfo (topic /camera/depth/frame_info),
# so that the exact hardware.camera.DepthFrame the perception saw can be rebuilt from the log.

std_msgs/Header header        # same stamp and frame_id as the frame's Image and CameraInfo
float64 timestamp             # [s] DepthFrame.timestamp exactly (the header stamp is rounded to ns)
float64 depth_scale           # [m] per depth unit (D405: 1e-4)
uint64 frame_number
string serial
string intrinsics_model       # CameraIntrinsics.model as the driver named it ("brown_conrady", "none", ...)
string[] meta_keys            # DepthFrame.meta, keys
float64[] meta_values         # DepthFrame.meta, values (same order)
