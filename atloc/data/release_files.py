"""The original AtLoc release's split and statistics files, written out verbatim.

Each entry is the text of ``data/<key>`` in github.com/BingCS/AtLoc at commit
``1f540b6ac3a0c36b1afa6f5cc17536aa68c56178`` (unchanged since the repository's first commit,
2d62acd), byte for byte: the release protocol and ``atloc import`` use the release's own splits and
statistics without a network. ``atloc.data.release`` parses them by the rules of the release's loaders
(``data/dataloaders.py``); ``tests/atloc/data/test_release.py`` holds the values parsed.
"""

#: Where the files were read.
SOURCE_REPOSITORY = "BingCS/AtLoc"
SOURCE_COMMIT = "1f540b6ac3a0c36b1afa6f5cc17536aa68c56178"

#: ``<Dataset>/<scene>/<file>`` (the path under the release's ``data/``) -> the file's text.
FILES: dict[str, str] = {
    "RobotCar/loop/train_split.txt": "2014-06-26-09-24-58\n2014-06-26-08-53-56\n",
    "RobotCar/loop/test_split.txt": (
        "# 2014-05-14-13-50-20\n"
        "# 2014-05-14-13-46-12\n"
        "2014-06-23-15-36-04\n"
        "# 2014-06-23-15-41-25\n"),
    "RobotCar/loop/stats.txt": "0.4924442 0.4984831 0.5621617\n0.0934229 0.0932571 0.1091389\n",
    "RobotCar/loop/pose_stats.txt": "5736292.7289502 620253.0134265 110.5609196\n110.9067456 98.5294802 1.3838869\n",
    "RobotCar/full/train_split.txt": "2014-11-28-12-07-13\n2014-12-02-15-30-08\n",
    "RobotCar/full/test_split.txt": "2014-12-12-10-45-15\n2014-12-09-13-21-02\n",
    "RobotCar/full/stats.txt": "0.5545220 0.5545220 0.5545220\n0.0902526 0.0902526 0.0902526\n",
    "RobotCar/full/pose_stats.txt": (
        "5735463.5530597 620011.0471804 104.4224044\n"
        "369.8005511 265.4193959 3.1115201\n"),
    "7Scenes/chess/train_split.txt": "sequence1\nsequence2\nsequence4\nsequence6\n",
    "7Scenes/chess/test_split.txt": "sequence3\nsequence5\n",
    "7Scenes/chess/stats.txt": (
        "5.009650708326967017e-01 4.413125411911532625e-01 4.458285283490354689e-01\n"
        "4.329720281018845096e-02 5.278270383679337097e-02 4.760929057962018374e-02\n"),
    "7Scenes/chess/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/fire/train_split.txt": "sequence1\nsequence2\n",
    "7Scenes/fire/test_split.txt": "sequence3\nsequence4\n",
    "7Scenes/fire/stats.txt": (
        "5.222627479256024552e-01 4.620521564670138082e-01 4.212473626365915158e-01\n"
        "5.550322239689903236e-02 5.943252514694064015e-02 5.525370066993806617e-02\n"),
    "7Scenes/fire/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/heads/train_split.txt": "sequence2\n",
    "7Scenes/heads/test_split.txt": "sequence1\n",
    "7Scenes/heads/stats.txt": (
        "4.570619554738562518e-01 4.504317877348855137e-01 4.586057516467524908e-01\n"
        "7.874170624948270691e-02 7.747845434384653673e-02 7.183367877515742239e-02\n"),
    "7Scenes/heads/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/office/train_split.txt": "sequence1\nsequence3\nsequence4\nsequence5\nsequence8\nsequence10\n",
    "7Scenes/office/test_split.txt": "sequence2\nsequence6\nsequence7\nsequence9",
    "7Scenes/office/stats.txt": (
        "4.703657901067226921e-01 4.414751487847252132e-01 4.351020758221028628e-01\n"
        "7.105139804377599844e-02 7.191485421006868495e-02 6.783299267371162289e-02\n"),
    "7Scenes/office/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/pumpkin/train_split.txt": "sequence2\nsequence3\nsequence6\nsequence8\n",
    "7Scenes/pumpkin/test_split.txt": "sequence1\nsequence7\n",
    "7Scenes/pumpkin/stats.txt": (
        "5.503370888799515859e-01 4.492568432042766124e-01 4.579284152018213705e-01\n"
        "4.053158612557544727e-02 4.899782680513672939e-02 3.385843494567825074e-02\n"),
    "7Scenes/pumpkin/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/redkitchen/train_split.txt": (
        "sequence1\n"
        "sequence2\n"
        "sequence5\n"
        "sequence7\n"
        "sequence8\n"
        "sequence11\n"
        "sequence13\n"),
    "7Scenes/redkitchen/test_split.txt": "# sequence3\n# sequence4\n# sequence6\nsequence12\n# sequence14\n",
    "7Scenes/redkitchen/stats.txt": (
        "5.262172203420504291e-01 4.400453064527823366e-01 4.320846191351511711e-01\n"
        "4.872459633076364760e-02 6.484063059696282272e-02 5.724255797232574716e-02\n"),
    "7Scenes/redkitchen/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
    "7Scenes/stairs/train_split.txt": "sequence2\nsequence3\nsequence5\nsequence6\n",
    "7Scenes/stairs/test_split.txt": "sequence1\nsequence4\n",
    "7Scenes/stairs/stats.txt": (
        "4.472714732115506964e-01 4.312183359438830910e-01 4.291487246732026972e-01\n"
        "3.258580609153208241e-02 2.618736971489385446e-02 1.208855922484347589e-02\n"),
    "7Scenes/stairs/pose_stats.txt": "0.0000000 0.0000000 0.0000000\n1.0000000 1.0000000 1.0000000\n",
}
