"""Inference runtimes besides torch: ONNX export (`light3dpose export`) and the OpenVINO /
ONNX Runtime backends that run the 2D network and the V2V behind the Estimator (no ROS)."""
