"""One landing: the simulator, the guidance and the recorder node with the problem's parameter file.

    ros2 launch lander_guidance landing.launch.py [problem:=quad_qc]

The nodes read ``share/lander_guidance/config/<problem>.yaml``; the launch ends when the simulator has landed.
``lander run`` starts the same three nodes with the same files where ``launch`` is not installed.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'lander_guidance'
EXECUTABLES = ('sim_node', 'dnn_node', 'recorder_node')  # console_scripts of setup.py
CONFIG_DIR = 'config'
PROBLEMS = ('quad_qc', 'quad_toc', 'ssc_qc', 'ssc_moc', 'rwsc_qc', 'rwsc_moc', 'tvr_qc', 'tvr_moc')  # <name>.yaml


def generate_launch_description() -> LaunchDescription:
    problem = LaunchConfiguration('problem')
    parameters = PathJoinSubstitution([FindPackageShare(PACKAGE), CONFIG_DIR, [problem, '.yaml']])
    nodes = [Node(package=PACKAGE, executable=name, name=name, parameters=[parameters], output='screen',
                  on_exit=Shutdown() if name == 'sim_node' else None)
             for name in EXECUTABLES]
    return LaunchDescription([
        DeclareLaunchArgument('problem', default_value='quad_qc', choices=list(PROBLEMS),
                              description='parameter file config/<problem>.yaml'),
        *nodes,
    ])
