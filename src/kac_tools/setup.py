from glob import glob

from setuptools import find_packages, setup

package_name = 'kac_tools'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/foxglove', glob('foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='kac maintainers',
    maintainer_email='kac@example.com',
    description='See package.xml',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = kac_tools.bags.recorder:main',
            'analyze = kac_tools.reports.analyze:main',
            'play = kac_tools.bags.play:main',
            'bag = kac_tools.bags.bag:main',
        ],
    },
)
